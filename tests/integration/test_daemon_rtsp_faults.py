"""Camera faults against a real GStreamer RTSP test camera on loopback (kill -9, SIGSTOP, restart)."""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import daemon_media as dm
from polling import wait_until
from rtsp_camera import RtspCamera

from service.config.model import CameraConfig
from service.hub import CameraHub
from service.sources import LatestFrame, SourceReader, StallWatchdog
from service.types import CameraInfo, CameraState, CameraStatus

pytestmark = [
    pytest.mark.rtsp,
    pytest.mark.skipif(not RtspCamera.available(), reason="GStreamer RTSP server (gi) is not installed"),
]


class Watched:
    """A ``SourceReader`` + watchdog on one camera, recording every status."""

    def __init__(self, url: str, **camera: object) -> None:
        self.cam = CameraHub(CameraInfo("c", "c", "test"))
        self.statuses: list[tuple[float, CameraStatus]] = []
        self._cond = threading.Condition()
        self.cam.status.subscribe(self._on_status)
        config = CameraConfig(id="c", source=url, **camera)  # type: ignore[arg-type]
        self.reader = SourceReader(config, self.cam, LatestFrame(), work_side=640)
        self.watchdog = StallWatchdog([self.reader], interval_s=0.2)

    def _on_status(self, status: CameraStatus) -> None:
        with self._cond:
            self.statuses.append((time.monotonic(), status))
            self._cond.notify_all()

    def wait_state(self, state: CameraState, timeout: float, since: float = 0.0) -> float | None:
        """Monotonic time of the first ``state`` published after ``since``, waiting up to ``timeout``."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for t, s in self.statuses:
                    if t >= since and s.state is state:
                        return t
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)

    def frames_after(self, n: int, timeout: float) -> bool:
        target = self.cam.counters.frames_in + n
        return wait_until(lambda: self.cam.counters.frames_in >= target, timeout)

    def __enter__(self) -> Watched:
        self.reader.start()
        self.watchdog.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.watchdog.stop()
        self.reader.stop()
        assert self.reader.join(12.0), "reader thread did not stop"


def test_camera_absent_at_start_then_appears(tmp_path: Path) -> None:
    port = dm.free_port()
    with Watched(f"rtsp://127.0.0.1:{port}/cam", reconnect_min_s=1.0, reconnect_max_s=4.0) as w:
        assert w.wait_state(CameraState.RECONNECTING, 30.0) is not None
        assert w.cam.counters.frames_in == 0
        with RtspCamera(port):  # picked up by the reader's own retries, no restart
            assert w.wait_state(CameraState.STREAMING, 60.0) is not None
            assert w.frames_after(10, 30.0)
        delays = w.reader.delays
        assert delays and all(1.0 <= d <= 4.0 for d in delays)


def test_killed_mid_stream_and_restarted() -> None:
    port = dm.free_port()
    camera = RtspCamera(port).start()
    try:
        with Watched(camera.url, reconnect_min_s=1.0, reconnect_max_s=4.0, stall_timeout_s=3.0) as w:
            assert w.wait_state(CameraState.STREAMING, 10.0) is not None
            assert w.frames_after(5, 30.0)
            camera.kill()
            killed = time.monotonic()
            assert w.wait_state(CameraState.RECONNECTING, 30.0, since=killed) is not None
            tries = w.cam.counters.reconnects
            assert wait_until(lambda: w.cam.counters.reconnects > tries, 30), (
                "no retry while the camera was down"
            )
            camera = RtspCamera(port).start()
            restarted = time.monotonic()
            back = w.wait_state(CameraState.STREAMING, 60.0, since=restarted)
            assert back is not None, w.statuses[-3:]
            assert w.frames_after(5, 30.0)
    finally:
        camera.kill()


def test_frozen_camera_is_stalled_by_the_read_timeout_and_recovers() -> None:
    with (
        RtspCamera(dm.free_port()) as camera,
        Watched(camera.url, stall_timeout_s=3.0, reconnect_max_s=2.0) as w,
    ):
        assert w.wait_state(CameraState.STREAMING, 10.0) is not None
        assert w.frames_after(5, 30.0)
        camera.freeze()
        frozen = time.monotonic()
        stalled_at = w.wait_state(CameraState.STALLED, 60.0, since=frozen)
        assert stalled_at is not None, w.statuses[-3:]
        stalled = next(s for t, s in w.statuses if t == stalled_at and s.state is CameraState.STALLED)
        assert "for 3 s" in stalled.detail, stalled  # stalled by stall_timeout_s, nothing else
        camera.thaw()
        thawed = time.monotonic()
        assert w.wait_state(CameraState.STREAMING, 60.0, since=thawed) is not None
        assert w.frames_after(5, 30.0)


def test_socket_that_accepts_and_never_answers_times_out() -> None:
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted: list[socket.socket] = []
    threading.Thread(
        target=lambda: [accepted.append(server.accept()[0]) for _ in range(8)], daemon=True
    ).start()
    port = server.getsockname()[1]
    try:
        with Watched(f"rtsp://127.0.0.1:{port}/cam", open_timeout_s=2.0, reconnect_min_s=1.0) as w:
            assert w.wait_state(CameraState.RECONNECTING, 60.0) is not None  # gave up opening: no hang
            assert w.cam.counters.frames_in == 0
        assert accepted  # it did connect
    finally:
        server.close()
        for conn in accepted:
            conn.close()


def test_credentials_never_reach_status_or_logs(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("DEBUG")
    secret = "Zq9-secret-pw"
    port = dm.free_port()
    with RtspCamera(port, user="admin", password="right-one"):
        url = f"rtsp://admin:{secret}@127.0.0.1:{port}/cam"  # wrong password: FFmpeg's 401 names the URL
        with Watched(url, reconnect_min_s=0.5, reconnect_max_s=1.0) as w:
            assert w.wait_state(CameraState.RECONNECTING, 10.0) is not None
            tries = w.cam.counters.reconnects
            assert wait_until(lambda: w.cam.counters.reconnects >= tries + 2, 30), "no more tries"
    details = " ".join(s.detail for _, s in w.statuses)
    assert "401" in details or "nauthorized" in details
    assert secret not in details and secret not in caplog.text
    assert "admin" not in details  # the user name is redacted too
    assert w.reader.display_source == f"rtsp://***@127.0.0.1:{port}/cam"


def proc_stats() -> tuple[int, int, int]:
    """(open fds, threads, resident kB) of this process."""
    fds = len(os.listdir("/proc/self/fd"))
    threads = len(os.listdir("/proc/self/task"))
    status = Path("/proc/self/status").read_text().splitlines()
    rss = next(int(line.split()[1]) for line in status if line.startswith("VmRSS"))
    return fds, threads, rss


def zombies() -> list[int]:
    me = os.getpid()
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] == "Z" and int(fields[1]) == me:
            found.append(int(pid))
    return found


@pytest.mark.slow
def test_100_kill_restart_cycles_leak_nothing() -> None:
    port = dm.free_port()
    camera = RtspCamera(port).start()
    samples: list[tuple[int, int, int]] = []
    try:
        with Watched(camera.url, reconnect_min_s=0.05, reconnect_max_s=0.2, stall_timeout_s=2.0) as w:
            assert w.wait_state(CameraState.STREAMING, 10.0) is not None
            for cycle in range(100):
                assert w.frames_after(2, 10.0), f"no frames in cycle {cycle}"
                camera.kill()
                camera = RtspCamera(port).start()
                if cycle in (9, 99):
                    assert w.frames_after(2, 10.0)
                    samples.append(proc_stats())
            assert w.reader.alive
    finally:
        camera.kill()
    (fds10, threads10, rss10), (fds100, threads100, rss100) = samples
    assert fds100 <= fds10 + 3, samples
    assert threads100 <= threads10 + 2, samples
    assert rss100 - rss10 < 40_000, samples  # kB: flat, not growing per cycle
    assert zombies() == []
