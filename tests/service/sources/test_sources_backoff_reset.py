"""Reconnect delays start over only after a source has streamed for a while.

A real MJPEG-over-HTTP camera on loopback that streams for ``burst_s`` seconds per connection and
then hangs up; the reader redials it each time.
"""

from __future__ import annotations

import contextlib
import http.server
import threading
import time
from collections.abc import Callable, Iterator

import cv2
import daemon_media as dm
import pytest
from polling import wait_until

from service.config.model import CameraConfig
from service.hub import CameraHub
from service.sources import LatestFrame, SourceReader

BOUNDARY = "frameboundary"

pytestmark = pytest.mark.timeout(120)


@contextlib.contextmanager
def flapping_camera(burst_s: float) -> Iterator[str]:
    """An MJPEG camera that hangs up ``burst_s`` seconds into every connection; yields its URL."""

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
            self.end_headers()
            end = time.monotonic() + burst_s
            i = 0
            try:
                while time.monotonic() < end:
                    ok, jpeg = cv2.imencode(".jpg", dm.moving_frame(i, 160, 120))
                    assert ok
                    data = jpeg.tobytes()
                    head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n"
                    self.wfile.write(head.encode() + data + b"\r\n")
                    i += 1
                    time.sleep(1 / 20)
            except (BrokenPipeError, ConnectionResetError):
                pass
            self.close_connection = True

        def log_message(self, *args: object) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/mjpeg"
    finally:
        server.shutdown()
        server.server_close()


def reconnect_delays(
    url: str, make_cam: Callable[[str], tuple[CameraHub, object]], reset_after_s: float, n: int
) -> list[float]:
    """The first ``n`` reconnect delays of a reader on ``url`` (min 0.1 s, max 1.6 s)."""
    cam, _ = make_cam("cam0")
    camera = CameraConfig(id="cam0", source=url, reconnect_min_s=0.1, reconnect_max_s=1.6)
    reader = SourceReader(camera, cam, LatestFrame(), work_side=320, backoff_reset_after_s=reset_after_s)
    reader.start()
    try:
        wait_until(lambda: len(reader.delays) >= n, 90)
    finally:
        reader.stop()
        reader.join(10)
    assert len(reader.delays) >= n, f"only {len(reader.delays)} reconnects"
    assert cam.counters.frames_in > 0
    return reader.delays[:n]


def test_a_source_that_drops_soon_after_each_connect_keeps_backing_off(make_cam) -> None:  # type: ignore[no-untyped-def]
    with flapping_camera(burst_s=0.4) as url:
        delays = reconnect_delays(url, make_cam, reset_after_s=30.0, n=5)
        # 0.1, 0.2, 0.4, 0.8, 1.6 (+-25 %): each connection delivered frames, yet the delay grows
        assert delays[4] >= 1.2 and delays[3] >= 0.6, delays


def test_a_source_that_streamed_long_enough_starts_over_at_the_minimum(make_cam) -> None:  # type: ignore[no-untyped-def]
    with flapping_camera(burst_s=1.5) as url:
        delays = reconnect_delays(url, make_cam, reset_after_s=0.5, n=4)
        assert all(d <= 0.125 for d in delays), delays
