"""ApiServer life cycle (free port, bounded graceful stop, 1012 on stop) and the body limit."""

from __future__ import annotations

import socket
import threading

import httpx
import pytest
from api_support import Live
from polling import wait_until
from starlette.requests import Request
from starlette.responses import JSONResponse
from starlette.types import Receive, Scope, Send
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from service.api.limits import BodyLimitMiddleware
from service.config.model import HttpConfig
from service.errors import OccupancyError


def test_api_server_binds_a_free_port_and_reports_its_url(live: Live) -> None:
    assert live.server.port > 0 and live.server.url == f"http://127.0.0.1:{live.server.port}"
    assert httpx.get(f"{live.url}/api/v1/health").status_code == 200
    assert (
        threading.current_thread() is threading.main_thread()
    )  # started from here: no signal handlers taken


def test_api_server_busy_port_is_a_clear_error(live: Live) -> None:
    from service.api import create_app
    from service.api.server import ApiServer

    config = HttpConfig(host="127.0.0.1", port=live.server.port)
    with pytest.raises(OccupancyError, match="cannot listen"):
        ApiServer(create_app(live.hub, None, config), config).start()


def test_api_stop_closes_every_stream_itself_then_the_port(live: Live) -> None:
    """stop() closes the streams from the app (1012 with its reason, not uvicorn's bare shutdown),
    every stream's handler has finished when it returns, and nothing listens any more."""
    with (
        connect(f"{live.ws_url}/api/v1/cameras/cam0/video") as video,
        connect(f"{live.ws_url}/api/v1/cameras/cam0/events") as events,
        httpx.Client(base_url=live.url, timeout=10) as http,
        http.stream("GET", "/api/v1/cameras/cam0/stream.mjpeg") as mjpeg,
    ):
        video.recv(timeout=5)
        events.recv(timeout=5)
        parts = mjpeg.iter_bytes()
        next(parts)
        assert sum(live.ctx.clients.now.values()) == 3
        live.server.stop(10.0)
        assert sum(live.ctx.clients.now.values()) == 0  # every handler left, its slot released
        for ws in (video, events):
            with pytest.raises(ConnectionClosed):
                while True:
                    ws.recv(timeout=5)
            assert ws.close_code == 1012 and ws.close_reason == "service restart"
        for _ in parts:  # the MJPEG stream ends too
            pass
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"{live.url}/api/v1/health", timeout=2)


def test_api_body_over_the_limit_is_413_up_front(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(max_body_bytes=2048)
    with live.client() as http:
        big = http.post("/api/v1/cameras", content=b"x" * 4096)
        small = http.post("/api/v1/cameras", content=b"x" * 100)
    assert big.status_code == 413 and big.json()["error"] == "payload_too_large"
    assert small.status_code == 405  # within the limit it reaches routing


def _echo_server(max_bytes: int) -> tuple[object, int]:
    """A tiny app that reads its whole body, behind the middleware, on a real uvicorn."""
    import uvicorn

    async def echo(scope: Scope, receive: Receive, send: Send) -> None:
        body = await Request(scope, receive).body()
        await JSONResponse({"read": len(body)})(scope, receive, send)

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(
        uvicorn.Config(BodyLimitMiddleware(echo, max_bytes), log_level="warning", lifespan="off")
    )
    threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True).start()
    assert wait_until(lambda: server.started, 30, 0.01), "uvicorn did not start"
    return server, sock.getsockname()[1]


def test_api_streamed_body_is_cut_at_the_limit() -> None:
    server, port = _echo_server(2048)

    def chunks(n: int):  # type: ignore[no-untyped-def]
        for _ in range(n):
            yield b"y" * 512

    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as http:
            ok = http.post("/", content=chunks(3))  # chunked: no Content-Length
            cut = http.post("/", content=chunks(100))
        assert ok.status_code == 200 and ok.json() == {"read": 1536}
        assert cut.status_code == 413 and cut.json()["error"] == "payload_too_large"
    finally:
        server.should_exit = True  # type: ignore[attr-defined]
