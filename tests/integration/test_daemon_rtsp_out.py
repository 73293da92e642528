"""The daemon's RTSP output (gst-rtsp-server in its sidecar) read by PyAV/FFmpeg over TCP and UDP on loopback."""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import av
import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import daemon_media as dm
from polling import wait_until
from rtsp_camera import RtspCamera

from service.app import Daemon
from service.config.model import CameraConfig, DaemonConfig

pytestmark = [
    pytest.mark.rtsp,
    pytest.mark.skipif(not RtspCamera.available(), reason="GStreamer RTSP server (gi) is not installed"),
]

TOKEN = "rtsp-Secret-9"
SIDE = 320  # the clip's frames (320x320) fit video.max_side: the output keeps their size


def make_config(tmp_path: Path, source: str, *, token: str | None = TOKEN, loop: bool = True) -> DaemonConfig:
    config = DaemonConfig(
        cameras=[CameraConfig(id="cam0", source=source, loop=loop, reconnect_min_s=0.2, reconnect_max_s=0.5)],
        data_dir=tmp_path / "data",
    )
    config.model.weights = dm.make_constant_weights(tmp_path / "constant.pt")
    config.model.detector = "sarm"  # the auto lifecycle has tests of its own
    config.zenoh.enabled = False
    config.store.enabled = False
    config.http.port = 0
    if token is not None:
        config.http.token = token  # type: ignore[assignment]
    config.rtsp.enabled = True
    config.rtsp.port = 0
    return config


@dataclass
class Served:
    daemon: Daemon

    def url(self, user: str | None = "occupancy", password: str | None = TOKEN, camera: str = "cam0") -> str:
        assert self.daemon.rtsp is not None
        port = self.daemon.rtsp.port
        cred = f"{user}:{password}@" if user is not None else ""
        return f"rtsp://{cred}127.0.0.1:{port}/{camera}"


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    tmp = tmp_path_factory.mktemp("rtsp-out")
    clip = dm.make_clip(tmp / "clip.mp4", frames=45, width=SIDE, height=SIDE)
    with Daemon(make_config(tmp, str(clip))) as daemon:
        yield Served(daemon)


def read_frames(url: str, frames: int, transport: str = "tcp") -> tuple[list[av.VideoFrame], bool]:
    """Decode ``frames`` frames from ``url``; also whether the first packet was a keyframe."""
    got: list[av.VideoFrame] = []
    first_key: bool | None = None
    with av.open(url, options={"rtsp_transport": transport, "stimeout": "20000000"}, timeout=30) as c:
        for packet in c.demux(video=0):
            if packet.size == 0:
                continue
            if first_key is None:
                first_key = bool(packet.is_keyframe)
            got.extend(packet.decode())  # type: ignore[arg-type]
            if len(got) >= frames:
                break
    return got, bool(first_key)


@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_rtsp_decodes_frames_of_the_output_size(served: Served, transport: str) -> None:
    frames, _ = read_frames(served.url(), 10, transport)
    assert len(frames) >= 10
    fmt = served.daemon.hub.get("cam0").video_format  # type: ignore[union-attr]
    assert fmt is not None and (fmt.width, fmt.height) == (SIDE, SIDE)
    assert {(f.width, f.height) for f in frames} == {(SIDE, SIDE)}


def test_rtsp_two_clients_at_once_and_a_late_joiner_starts_at_a_keyframe(served: Served) -> None:
    results: dict[str, tuple[list[av.VideoFrame], bool]] = {}
    errors: list[BaseException] = []
    first_running = threading.Event()

    def first() -> None:
        try:
            with av.open(served.url(), options={"rtsp_transport": "tcp"}, timeout=30) as c:
                frames: list[av.VideoFrame] = []
                for frame in c.decode(video=0):
                    frames.append(frame)
                    if len(frames) == 7:  # mid-GOP (video.gop 30): a late joiner must wait for a keyframe
                        first_running.set()
                    if "late" in results or len(frames) > 600:
                        break
                results["first"] = (frames, True)
        except BaseException as err:
            errors.append(err)
            first_running.set()

    thread = threading.Thread(target=first)
    thread.start()
    assert first_running.wait(60)
    assert served.daemon.rtsp.watchers["cam0"] == 1  # type: ignore[union-attr]
    late = read_frames(served.url(), 20, "udp")
    watchers_both = served.daemon.rtsp.watchers["cam0"]  # type: ignore[union-attr]
    results["late"] = late
    thread.join(60)
    assert not errors, errors
    frames, first_key = late
    assert first_key, "the late joiner's first packet is not a keyframe"
    assert frames[0].key_frame and len(frames) >= 20
    assert {(f.width, f.height) for f in frames} == {(SIDE, SIDE)}
    assert watchers_both == 2  # both were served at once
    assert len(results["first"][0]) > 20  # the first client kept decoding meanwhile


@pytest.mark.parametrize(
    ("user", "password"),
    [("occupancy", "wrong"), ("someone", TOKEN), (None, None)],
    ids=["password", "user", "none"],
)
def test_rtsp_refuses_wrong_or_missing_credentials(
    served: Served, user: str | None, password: str | None
) -> None:
    with pytest.raises(av.error.HTTPUnauthorizedError, match="401"):
        read_frames(served.url(user, password), 1)
    assert served.daemon.rtsp is not None and served.daemon.rtsp.watchers["cam0"] == 0  # no media made


def test_rtsp_state_in_health(served: Served) -> None:
    port = served.daemon.http_port
    body = httpx.get(
        f"http://127.0.0.1:{port}/api/v1/health", headers={"Authorization": f"Bearer {TOKEN}"}, timeout=5
    ).json()
    assert body["outputs"]["rtsp"] == f"on: rtsp://127.0.0.1:{served.daemon.rtsp.port}/{{camera}}"  # type: ignore[union-attr]
    assert body["outputs"]["hls"].startswith("on: ")
    assert "rtsp" not in body["degraded"]


def test_rtsp_unavailable_leaves_the_daemon_running_and_says_why(tmp_path: Path) -> None:
    clip = dm.make_clip(tmp_path / "clip.mp4", frames=15)
    config = make_config(tmp_path, str(clip), token=None)
    config.rtsp.python = str(tmp_path / "no-such-python3")
    with Daemon(config) as daemon:
        assert daemon.rtsp is None
        body = httpx.get(f"http://127.0.0.1:{daemon.http_port}/api/v1/health", timeout=5).json()
        assert body["status"] == "degraded" and "no-such-python3" in body["degraded"]["rtsp"]
        assert body["outputs"]["rtsp"].startswith("off: ") and "no-such-python3" in body["outputs"]["rtsp"]
    config.rtsp.enabled = False
    with Daemon(config) as daemon:
        body = httpx.get(f"http://127.0.0.1:{daemon.http_port}/api/v1/health", timeout=5).json()
        assert body["outputs"]["rtsp"].startswith("off: not enabled") and "rtsp" not in body["degraded"]


def test_rtsp_camera_restart_and_resolution_change_keep_the_url_working(tmp_path: Path) -> None:
    port = dm.free_port()
    camera = RtspCamera(port, size=(320, 240), fps=15).start()
    try:
        config = make_config(tmp_path, camera.url, token=None, loop=False)
        with Daemon(config) as daemon:
            served = Served(daemon)
            before, _ = read_frames(served.url(None, None), 5)
            size = {(f.width, f.height) for f in before}
            assert len(size) == 1
            reconnects = daemon.hub.get("cam0").counters.reconnects  # type: ignore[union-attr]
            camera.kill()
            camera = RtspCamera(port, size=(256, 192), fps=15).start()  # back, at another resolution
            cam = daemon.hub.get("cam0")
            assert cam is not None
            assert wait_until(lambda: cam.counters.reconnects > reconnects, 120, 0.1), (
                "the source never reopened"
            )
            after, first_key = read_frames(served.url(None, None), 10)
            assert first_key and len(after) >= 10
            assert {(f.width, f.height) for f in after} == size  # the output keeps its size (letterboxed)
            assert daemon.rtsp is not None and "rtsp" not in daemon.hub.degraded
    finally:
        camera.kill()


def test_rtsp_server_process_that_dies_is_started_again_on_the_same_port(tmp_path: Path) -> None:
    clip = dm.make_clip(tmp_path / "clip.mp4", frames=30)
    config = make_config(tmp_path, str(clip), token=None)
    config.rtsp.port = dm.free_port()
    with Daemon(config) as daemon:
        publisher = daemon.rtsp
        assert publisher is not None and publisher.port == config.rtsp.port
        url = Served(daemon).url(None, None)
        assert read_frames(url, 3)[0]
        pid = publisher.pid
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        assert wait_until(lambda: publisher.restarts > 0, 120, 0.1), "the RTSP server was not started again"
        assert publisher.pid not in (None, pid) and publisher.port == config.rtsp.port
        frames, first_key = read_frames(url, 5)
        assert first_key and len(frames) >= 5
        assert daemon.hub.outputs["rtsp"] == f"on: rtsp://127.0.0.1:{config.rtsp.port}/{{camera}}"
        assert "rtsp" not in daemon.hub.degraded
