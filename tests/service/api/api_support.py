"""Fixtures: a real hub fed with real H.264 (PyAV libx264), the real app on a real uvicorn server."""

from __future__ import annotations

import base64
import os
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from bench.synthetic_feed import SyntheticFeed, synthetic_hub
from service.api import create_app
from service.api.context import ApiContext
from service.api.server import ApiServer
from service.config.model import HttpConfig
from service.hub import Hub
from service.types import CameraId, CrossingHistory, HistoryPoint, VisitHistory

WIDTH, HEIGHT = 320, 240


class MemoryHistory:
    """A ``HistoryReader`` over rows kept in memory: ``(epoch seconds, count, smoothed)``."""

    def __init__(self, rows: dict[CameraId, list[tuple[float, int, float]]]) -> None:
        self.rows = rows
        self.calls: list[tuple[CameraId, float, float, float | None, int]] = []

    def query(
        self, camera: CameraId, since: float, until: float, step: float | None = None, limit: int = 10_000
    ) -> list[HistoryPoint]:
        self.calls.append((camera, since, until, step, limit))
        rows = [r for r in self.rows.get(camera, []) if since <= r[0] < until]
        if step is None:
            return [HistoryPoint(t, c, s, c, c, 1) for t, c, s in rows][:limit]
        buckets: dict[float, list[tuple[float, int, float]]] = {}
        for row in rows:
            buckets.setdefault(since + (row[0] - since) // step * step, []).append(row)
        return [
            HistoryPoint(
                start,
                sum(r[1] for r in b) / len(b),
                sum(r[2] for r in b) / len(b),
                min(r[1] for r in b),
                max(r[1] for r in b),
                len(b),
            )
            for start, b in sorted(buckets.items())
        ][:limit]

    def zone_visits(
        self, camera: CameraId, zone: str, since: float, until: float, limit: int = 10_000
    ) -> VisitHistory:
        """No visits kept here (the real store's are tested over HTTP in test_api_zone_line_history)."""
        return VisitHistory((), 0, 0.0, 0.0)

    def line_crossings(
        self, camera: CameraId, line: str, since: float, until: float, limit: int = 10_000
    ) -> CrossingHistory:
        return CrossingHistory((), 0, 0)


@dataclass
class Live:
    server: ApiServer
    hub: Hub
    feed: SyntheticFeed
    config: HttpConfig
    history: MemoryHistory | None

    @property
    def url(self) -> str:
        return self.server.url

    @property
    def ws_url(self) -> str:
        return self.server.url.replace("http://", "ws://")

    @property
    def ctx(self) -> ApiContext:
        ctx: ApiContext = self.server.app.state.api
        return ctx

    def client(self, **kw: Any) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=10, **kw)


@pytest.fixture
def serve() -> Iterator[Callable[..., Live]]:
    """``serve(**http_config)`` -> a started :class:`Live` (stopped at teardown)."""
    started: list[Live] = []

    def start(
        *,
        history: MemoryHistory | bool | None = True,
        fps: float = 30.0,
        gop: int = 15,
        cameras: int = 1,
        feed: dict[str, Any] | None = None,
        **http: Any,
    ) -> Live:
        config = HttpConfig(host="127.0.0.1", port=0, **http)
        hub, feeds = synthetic_hub(cameras, width=WIDTH, height=HEIGHT, fps=fps, gop=gop, **(feed or {}))
        if history is True:
            history = MemoryHistory({})
        reader = history if isinstance(history, MemoryHistory) else None
        server = ApiServer(create_app(hub, reader, config), config)
        server.start()
        feeds[0].start()  # further cameras stay silent (no frame, no count yet)
        live = Live(server, hub, feeds[0], config, reader)
        started.append(live)
        feeds[0].wait_frames(3)
        return live

    yield start
    for live in started:
        live.server.stop(2.0)
        live.feed.stop()


@pytest.fixture
def live(serve: Callable[..., Live]) -> Live:
    return serve()


@pytest.fixture(autouse=True)
def _no_env_token(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OCCUPANCY_TOKEN", raising=False)


def read_head(sock: socket.socket, size: int = 1) -> bytes:
    """What ``sock`` receives up to the end of an HTTP head (``recv(size)`` at a time, so with
    ``size`` > 1 part of the body may come too), or until the peer closes."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(size)
        if not chunk:
            break
        data += chunk
    return data


def raw_ws_handshake(
    host: str, port: int, path: str, *, rcvbuf: int | None = None, headers: dict[str, str] | None = None
) -> tuple[socket.socket, bytes]:
    """Open a WebSocket by hand (for a client that then never reads); returns the socket and the head."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.settimeout(5)
    sock.connect((host, port))
    key = base64.b64encode(os.urandom(16)).decode()
    extra = "".join(f"{k}: {v}\r\n" for k, v in (headers or {}).items())
    sock.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n{extra}\r\n"
        ).encode()
    )
    return sock, read_head(sock)


def web_root() -> Path:
    return Path(__file__).resolve().parents[3] / "clients" / "web"
