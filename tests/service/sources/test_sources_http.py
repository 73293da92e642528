"""HTTP sources on loopback: an MJPEG camera (multipart/x-mixed-replace) and an HLS playlist."""

from __future__ import annotations

import functools
import http.server
import threading
import time
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import av
import cv2
import daemon_media as dm
import pytest
from polling import wait_until

from service.config.model import CameraConfig
from service.sources import LatestFrame, SourceReader
from service.types import CameraState

BOUNDARY = "frameboundary"


class MjpegHandler(http.server.BaseHTTPRequestHandler):
    def do_GET(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        self.end_headers()
        try:
            for i in range(10_000):
                ok, jpeg = cv2.imencode(".jpg", dm.moving_frame(i, 240, 180))
                assert ok
                data = jpeg.tobytes()
                self.wfile.write(
                    f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n".encode()
                )
                self.wfile.write(data + b"\r\n")
                time.sleep(1 / 20)
        except (BrokenPipeError, ConnectionResetError):
            pass

    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture
def http_server(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """A threaded HTTP server on 127.0.0.1: ``/mjpeg`` streams JPEGs, other paths serve ``tmp_path``."""
    root = tmp_path / "www"
    root.mkdir()

    class Handler(MjpegHandler, http.server.SimpleHTTPRequestHandler):
        def do_GET(self) -> None:
            if self.path.startswith("/mjpeg"):
                MjpegHandler.do_GET(self)
            else:
                http.server.SimpleHTTPRequestHandler.do_GET(self)

    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Handler, directory=str(root))
    )
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}", root
    server.shutdown()
    server.server_close()


def read_some(url: str, make_cam, n: int, timeout: float = 15.0):  # type: ignore[no-untyped-def]
    cam, log = make_cam()
    box = LatestFrame()
    reader = SourceReader(CameraConfig(id="cam0", source=url), cam, box, work_side=1024)
    reader.start()
    wait_until(lambda: cam.counters.frames_in >= n, timeout)
    frame = box.peek()
    reader.stop()
    reader.join(5)
    return cam, log, frame


def test_mjpeg_over_http(http_server: tuple[str, Path], make_cam) -> None:  # type: ignore[no-untyped-def]
    base, _ = http_server
    cam, log, frame = read_some(base + "/mjpeg", make_cam, 10)
    assert cam.counters.frames_in >= 10
    assert CameraState.STREAMING in log.states
    assert frame is not None and frame.original_size == (240, 180)


def test_hls_playlist_over_http(http_server: tuple[str, Path], make_cam) -> None:  # type: ignore[no-untyped-def]
    base, root = http_server
    with av.open(
        str(root / "live.m3u8"), "w", format="hls", options={"hls_time": "1", "hls_list_size": "0"}
    ) as out:
        stream = out.add_stream("libx264", rate=Fraction(15))
        stream.width, stream.height, stream.pix_fmt = 320, 240, "yuv420p"
        stream.options = {"preset": "ultrafast", "g": "15"}
        for i in range(45):
            for packet in stream.encode(
                av.VideoFrame.from_ndarray(dm.moving_frame(i, 320, 240), format="bgr24")
            ):
                out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)
    cam, _, frame = read_some(base + "/live.m3u8", make_cam, 20)
    assert cam.counters.frames_in >= 20
    assert frame is not None and frame.original_size == (320, 240)
