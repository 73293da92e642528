"""The API inside the real daemon (sources, detector, encoder, SQLite store) on a rendered clip."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import av
import httpx
import pytest
from websockets.sync.client import connect

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))
import daemon_media as dm
from polling import wait_until

from service.config.model import CameraConfig, DaemonConfig


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    from service.app import Daemon

    tmp = tmp_path_factory.mktemp("api-daemon")
    weights = dm.make_tiny_weights(tmp / "tiny.pt")
    clip = dm.make_clip(tmp / "clip.mp4", frames=30, width=320, height=320, fps=15)
    config = DaemonConfig(
        cameras=[CameraConfig(id="cam0", source=str(clip), loop=True)], data_dir=tmp / "data"
    )
    config.model.weights = weights
    config.model.detector = "sarm"  # the auto lifecycle has tests of its own
    config.http.port = 0
    config.zenoh.enabled = False
    config.store.flush_interval_s = 0.2
    with Daemon(config) as d:
        yield d


@pytest.mark.slow
def test_api_on_the_real_daemon_counts_history_and_video(daemon, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    url = f"http://127.0.0.1:{daemon.http_port}"
    cam = daemon.hub.get("cam0")
    with httpx.Client(base_url=url, timeout=10) as http:
        counted = lambda: http.get("/api/v1/cameras/cam0/count").json()["count"] is not None  # noqa: E731
        assert wait_until(lambda: counted() and cam.video_format is not None, 30, 0.2), "no count or video"
        count = http.get("/api/v1/cameras/cam0/count").json()
        assert isinstance(count["count"], int) and count["timestamp"].endswith("Z")
        hist: dict[str, Any] = {"points": []}

        def flushed() -> bool:  # the store flushes every 0.2 s; a loaded machine may take longer
            nonlocal hist
            hist = http.get("/api/v1/cameras/cam0/history", params={"step": 1}).json()
            return bool(hist["points"])

        assert wait_until(flushed, 30), "no history point within 30 s"
        assert hist["points"][0]["samples"] >= 1
        assert http.get("/api/v1/cameras/cam0/snapshot.jpg").headers["content-type"] == "image/jpeg"
        assert http.get("/api/v1/health").json()["cameras"] == {"cam0": "streaming"}
    fmt = cam.video_format
    with connect(f"ws://127.0.0.1:{daemon.http_port}/api/v1/cameras/cam0/video") as ws:
        init = json.loads(ws.recv(timeout=10))
        data = [ws.recv(timeout=10) for _ in range(11)]
    assert init["codec"] == fmt.codec and (init["width"], init["height"]) == (fmt.width, fmt.height)
    path = tmp_path / "daemon.mp4"
    path.write_bytes(b"".join(data))  # type: ignore[arg-type]
    with av.open(str(path)) as container:
        frames = list(container.decode(video=0))
    assert len(frames) == 10 and {(f.width, f.height) for f in frames} == {(fmt.width, fmt.height)}
