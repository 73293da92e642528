"""Sources that never answer: the open timeout's own message, and health degraded while an open hangs.

A real TCP listener on loopback that accepts and never says a word; a real FIFO without a writer (its
open blocks in the kernel, where FFmpeg's timeout cannot reach); a real daemon's /api/v1/health.
"""

from __future__ import annotations

import contextlib
import os
import socket
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.app import Daemon
from service.config.model import CameraConfig, DaemonConfig
from service.hub import CameraHub
from service.sources import LatestFrame, SourceReader
from service.types import CameraState

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def silent_peer() -> Iterator[int]:
    """A loopback port that accepts every connection and never sends a byte; yields the port."""
    server = socket.create_server(("127.0.0.1", 0))
    accepted: list[socket.socket] = []

    def accept() -> None:
        while True:
            try:
                accepted.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    try:
        yield server.getsockname()[1]
    finally:
        server.close()
        for conn in accepted:
            conn.close()


@pytest.mark.parametrize("scheme", ["rtsp", "http"])
def test_a_peer_that_accepts_and_never_answers_is_reported_as_no_answer(
    silent_peer: int, scheme: str, make_cam: Callable[[str], tuple[CameraHub, Any]]
) -> None:
    cam, states = make_cam("cam0")
    camera = CameraConfig(id="cam0", source=f"{scheme}://127.0.0.1:{silent_peer}/cam", open_timeout_s=1)
    reader = SourceReader(camera, cam, LatestFrame(), work_side=320)
    reader.start()
    try:
        status = states.wait_for(CameraState.RECONNECTING, 30)
    finally:
        reader.stop()
        assert reader.join(10)
    assert status is not None, states.states
    assert status.detail.startswith("cannot open: no answer within 1 s; retry in "), status.detail


@pytest.fixture
def fifo(tmp_path: Path) -> Iterator[Path]:
    """A named pipe with no writer: opening it for reading blocks until :func:`unblock`."""
    path = tmp_path / "camera.fifo"
    os.mkfifo(path)
    yield path
    unblock(path)


def unblock(path: Path) -> None:
    """Open ``path`` for writing and close it: a reader blocked in its open returns (and reads EOF)."""
    with contextlib.suppress(OSError):  # ENXIO: no reader waiting, nothing blocked
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))


def test_a_camera_whose_open_hangs_past_its_timeout_is_degraded_in_health(
    fifo: Path, tmp_path: Path, constant_detector: Any, wait: Callable[..., Any]
) -> None:
    config = DaemonConfig(
        cameras=[CameraConfig(id="cam0", source=str(fifo), open_timeout_s=1)], data_dir=tmp_path / "data"
    )
    config.model.detector = "sarm"
    config.zenoh.enabled = False
    config.store.enabled = False
    config.http.port = 0
    with Daemon(config, detector=constant_detector) as daemon:
        url = f"http://127.0.0.1:{daemon.http_port}/api/v1/health"

        def degraded() -> dict[str, str]:
            doc: dict[str, str] = httpx.get(url, timeout=5).json()["degraded"]
            return doc

        assert wait(lambda: "camera:cam0" in degraded(), 30), degraded()
        reason = degraded()["camera:cam0"]
        assert reason.startswith("stalled: no frame 2 s after starting"), reason
        assert "open_timeout_s" in reason, reason
        unblock(fifo)  # the reader's open returns, so the daemon stops without a lingering thread
        assert wait(lambda: "cannot open" in degraded().get("camera:cam0", ""), 30), degraded()
