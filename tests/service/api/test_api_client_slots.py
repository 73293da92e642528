"""Stream client caps and dead clients, against the real app on a real uvicorn server.

Caps: with a cap of N, exactly N of M clients that connect at the same moment get in (video and
events WebSockets, MJPEG streams); the rest are refused (1013 with a reason, or 503 JSON with
``Retry-After``), and the slots come back when clients leave.

Dead clients: raw TCP sockets with a small receive buffer that finish the handshake and then never
read. They must lose their slots after ``http.client_send_timeout_s``, so that a new viewer gets in
while the cap was full of them, and a live viewer beside them keeps getting frames. Every wait is a
poll on a count with a generous deadline; nothing asserts on durations.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import threading
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import httpx
import pytest
from api_support import Live, raw_ws_handshake, read_head
from polling import wait_until
from prometheus_client.parser import text_string_to_metric_families
from websockets.asyncio.client import connect as aconnect
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from service.api import server as server_module

Serve = Callable[..., Live]

VIDEO = "/api/v1/cameras/cam0/video"
EVENTS = "/api/v1/cameras/cam0/events"
MJPEG = "/api/v1/cameras/cam0/stream.mjpeg?fps=15"
BOUNDARY = b"--occupancyframe"
SMALL_RCVBUF = 4096
NOISY = {"noise": True, "bitrate_kbps": 20_000}  # large fragments: a dead reader's buffers fill fast
DEADLINE_S = 60.0  # generous: the machine may be busy; the checks are on counts, not durations


# ----------------------------------------------------------------------------------------- helpers


def metric(live: Live, name: str, **labels: str) -> float:
    """One sample of ``GET /metrics`` (0 when absent), read over HTTP like a scraper does."""
    text = httpx.get(f"{live.url}/metrics", timeout=10).text
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name == name and all(sample.labels.get(k) == v for k, v in labels.items()):
                return float(sample.value)
    return 0.0


def in_use(live: Live, kind: str) -> int:
    return live.ctx.slots[kind].in_use


def dead_ws(live: Live, path: str) -> socket.socket:
    """A WebSocket that completes the handshake and then never reads."""
    sock, head = raw_ws_handshake("127.0.0.1", live.server.port, path, rcvbuf=SMALL_RCVBUF)
    assert b" 101 " in head.split(b"\r\n", 1)[0], head
    return sock


def dead_mjpeg(live: Live) -> socket.socket:
    """An MJPEG request whose client reads the status line and headers, then nothing more."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SMALL_RCVBUF)
    sock.settimeout(5)
    sock.connect(("127.0.0.1", live.server.port))
    port = live.server.port
    sock.sendall(f"GET {MJPEG} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode())
    head = read_head(sock)
    assert b" 200 " in head.split(b"\r\n", 1)[0], head
    return sock


def refusal(live: Live, path: str) -> tuple[int | None, str]:
    """Connect one WebSocket client and return the close code and reason it is refused with."""
    with connect(f"{live.ws_url}{path}", open_timeout=10) as ws, pytest.raises(ConnectionClosed):
        ws.recv(timeout=10)
    return ws.close_code, ws.close_reason or ""


def admitted_ws(live: Live, path: str) -> bool:
    """Whether a new WebSocket client gets in (receives a message rather than a close)."""
    with connect(f"{live.ws_url}{path}", open_timeout=10, max_size=None) as ws:
        try:
            ws.recv(timeout=10)
        except ConnectionClosed:
            return False
    return True


class StreamReader(threading.Thread):
    """A live client that reads until stopped; ``received`` counts what it read (messages, parts)."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url = url
        self.received = 0
        self.error: BaseException | None = None
        self._stop_reading = threading.Event()

    def run(self) -> None:
        try:
            self.read()
        except BaseException as err:  # reported by the test
            self.error = err

    def read(self) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        self._stop_reading.set()
        self.join(10)


R = TypeVar("R", bound="StreamReader")


class WsReader(StreamReader):
    """A live viewer: reads every message of one WebSocket until stopped."""

    def read(self) -> None:
        with connect(self.url, open_timeout=10, max_size=None) as ws:
            while not self._stop_reading.is_set():
                try:
                    ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                self.received += 1


class MjpegReader(StreamReader):
    """A live MJPEG client: counts the parts it reads until stopped."""

    def read(self) -> None:
        tail = b""
        with httpx.stream("GET", self.url, timeout=10) as response:
            response.raise_for_status()
            for chunk in response.iter_bytes():
                data = tail + chunk
                self.received += data.count(BOUNDARY)
                tail = data[-(len(BOUNDARY) - 1) :]
                if self._stop_reading.is_set():
                    return


@contextlib.contextmanager
def reading(reader: R, first: int = 3) -> Iterator[tuple[R, list[socket.socket]]]:
    """Start ``reader`` and wait for its ``first`` messages; yields it with a list for the dead
    clients the test opens. At the end: stops it, closes them, and checks it was never dropped."""
    reader.start()
    dead: list[socket.socket] = []
    try:
        assert wait_until(lambda: reader.received >= first, DEADLINE_S)
        yield reader, dead
    finally:
        reader.stop()
        for sock in dead:
            sock.close()
    assert reader.error is None  # the live client was never dropped beside the dead ones


# --------------------------------------------------------------------------- caps under concurrency


def answers(clients: int) -> tuple[Callable[[], None], asyncio.Event]:
    """``(answer, everyone)``: each client calls ``answer()``; ``everyone`` is set once all have."""
    everyone = asyncio.Event()
    answered = [0]

    def answer() -> None:
        answered[0] += 1
        if answered[0] == clients:
            everyone.set()

    return answer, everyone


async def _ws_rush(url: str, clients: int) -> list[tuple[str, int | None, str]]:
    """``clients`` WebSockets at once; each admitted one is held until every client has its answer."""
    answer, everyone = answers(clients)

    async def one() -> tuple[str, int | None, str]:
        async with aconnect(url, open_timeout=30, max_size=None) as ws:
            try:
                await asyncio.wait_for(ws.recv(), 30)
            except ConnectionClosed:
                answer()
                return "refused", ws.close_code, ws.close_reason or ""
            answer()
            await asyncio.wait_for(everyone.wait(), 60)
            return "admitted", None, ""

    return list(await asyncio.gather(*(one() for _ in range(clients))))


async def _mjpeg_rush(url: str, clients: int) -> list[tuple[int, Any, str | None]]:
    """``clients`` MJPEG requests at once; each 200 is held until every request has its answer."""
    answer, everyone = answers(clients)

    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=0)
    async with httpx.AsyncClient(timeout=30, limits=limits) as http:

        async def one() -> tuple[int, Any, str | None]:
            async with http.stream("GET", url) as response:
                if response.status_code == 200:
                    async for _ in response.aiter_bytes():
                        break  # a first part arrived
                    answer()
                    await asyncio.wait_for(everyone.wait(), 60)
                    return 200, None, None
                body = json.loads(await response.aread())
                answer()
                return response.status_code, body, response.headers.get("retry-after")

        return list(await asyncio.gather(*(one() for _ in range(clients))))


@pytest.mark.parametrize(
    ("path", "kind", "option", "noun"),
    [
        (VIDEO, "video", "max_video_clients", "video"),
        (EVENTS, "events", "max_event_clients", "event"),
    ],
)
def test_ws_cap_admits_exactly_n_of_m_concurrent_clients(
    serve: Serve, path: str, kind: str, option: str, noun: str
) -> None:
    cap, rush = 3, 16
    live = serve(**{option: cap})
    results = asyncio.run(_ws_rush(f"{live.ws_url}{path}", rush))
    admitted = [r for r in results if r[0] == "admitted"]
    refused = [r for r in results if r[0] == "refused"]
    assert len(admitted) == cap
    assert len(refused) == rush - cap
    assert {code for _, code, _ in refused} == {1013}
    assert all(f"too many {noun} clients (limit {cap})" in reason for _, _, reason in refused)
    # Everyone has left: the slots come back, and as many clients get in again.
    assert wait_until(lambda: in_use(live, kind) == 0, DEADLINE_S)
    assert metric(live, "occupancy_api_clients", camera="cam0", kind=kind) == 0
    again = asyncio.run(_ws_rush(f"{live.ws_url}{path}", cap))
    assert [r[0] for r in again] == ["admitted"] * cap


def test_mjpeg_cap_admits_exactly_n_of_m_concurrent_requests(serve: Serve) -> None:
    cap, rush = 2, 20
    live = serve(max_video_clients=cap)
    results = asyncio.run(_mjpeg_rush(f"{live.url}{MJPEG}", rush))
    ok = [r for r in results if r[0] == 200]
    busy = [r for r in results if r[0] != 200]
    assert len(ok) == cap
    assert len(busy) == rush - cap
    assert {status for status, _, _ in busy} == {503}
    assert all(body["error"] == "too_many_clients" for _, body, _ in busy)
    assert all(f"limit {cap}" in body["detail"] for _, body, _ in busy)
    assert {retry for _, _, retry in busy} == {"5"}
    assert wait_until(lambda: in_use(live, "mjpeg") == 0, DEADLINE_S)
    assert metric(live, "occupancy_api_clients", camera="cam0", kind="mjpeg") == 0
    again = asyncio.run(_mjpeg_rush(f"{live.url}{MJPEG}", cap))
    assert [r[0] for r in again] == [200] * cap


def test_video_events_and_mjpeg_each_have_their_own_cap(serve: Serve) -> None:
    live = serve(max_video_clients=1, max_event_clients=1)
    with (
        connect(f"{live.ws_url}{VIDEO}", open_timeout=10) as video,
        connect(f"{live.ws_url}{EVENTS}", open_timeout=10) as events,
        httpx.stream("GET", f"{live.url}{MJPEG}", timeout=10) as mjpeg,
    ):
        video.recv(timeout=10)
        events.recv(timeout=10)
        assert mjpeg.status_code == 200
        assert (in_use(live, "video"), in_use(live, "events"), in_use(live, "mjpeg")) == (1, 1, 1)
        assert refusal(live, VIDEO)[0] == 1013
        assert refusal(live, EVENTS)[0] == 1013
        assert httpx.get(f"{live.url}{MJPEG}", timeout=10).status_code == 503


# ------------------------------------------------------------------------------------- dead clients


def test_dead_video_viewers_are_dropped_and_a_new_viewer_gets_in(serve: Serve) -> None:
    cap = 4
    live = serve(fps=15, feed=NOISY, max_video_clients=cap, client_send_timeout_s=2.0)
    with reading(WsReader(f"{live.ws_url}{VIDEO}")) as (viewer, dead):
        dead += [dead_ws(live, VIDEO) for _ in range(cap - 1)]
        assert in_use(live, "video") == cap
        code, reason = refusal(live, VIDEO)  # the cap is full of clients that never read
        assert code == 1013 and "too many video clients" in reason
        before = viewer.received
        assert wait_until(lambda: in_use(live, "video") == 1, DEADLINE_S)
        assert metric(live, "occupancy_api_clients", camera="cam0", kind="video") == 1
        assert admitted_ws(live, VIDEO)  # a new viewer gets in
        assert wait_until(lambda: viewer.received >= before + 30, DEADLINE_S)
        if server_module.TCP_USER_TIMEOUT is not None:
            # The dead connections are closed at the server too, not only uncounted.
            assert wait_until(lambda: live.server.open_connections == 1, DEADLINE_S)


def test_dead_event_clients_are_dropped_and_a_new_client_gets_in(serve: Serve) -> None:
    cap = 3
    live = serve(max_event_clients=cap, client_send_timeout_s=2.0)
    with reading(WsReader(f"{live.ws_url}{EVENTS}")) as (reader, dead):
        dead += [dead_ws(live, EVENTS) for _ in range(cap - 1)]
        assert in_use(live, "events") == cap
        code, reason = refusal(live, EVENTS)
        assert code == 1013 and "too many event clients" in reason
        before = reader.received
        assert wait_until(lambda: in_use(live, "events") == 1, DEADLINE_S)
        assert metric(live, "occupancy_api_clients", camera="cam0", kind="events") == 1
        assert admitted_ws(live, EVENTS)
        assert wait_until(lambda: reader.received >= before + 10, DEADLINE_S)


def test_dead_mjpeg_clients_are_dropped_and_a_new_client_gets_in(serve: Serve) -> None:
    cap = 3
    live = serve(fps=15, feed=NOISY, max_video_clients=cap, client_send_timeout_s=2.0)
    with reading(MjpegReader(f"{live.url}{MJPEG}")) as (reader, dead):
        dead += [dead_mjpeg(live) for _ in range(cap - 1)]
        assert in_use(live, "mjpeg") == cap
        assert httpx.get(f"{live.url}{MJPEG}", timeout=10).status_code == 503
        before = reader.received
        assert wait_until(lambda: in_use(live, "mjpeg") == 1, DEADLINE_S)
        assert metric(live, "occupancy_api_clients", camera="cam0", kind="mjpeg") == 1
        with httpx.stream("GET", f"{live.url}{MJPEG}", timeout=10) as newcomer:
            assert newcomer.status_code == 200
            assert BOUNDARY in next(newcomer.iter_bytes())
        assert wait_until(lambda: reader.received >= before + 10, DEADLINE_S)


def test_send_deadline_alone_drops_dead_clients(serve: Serve, monkeypatch: pytest.MonkeyPatch) -> None:
    """Without TCP_USER_TIMEOUT (platforms that lack it) the per-send deadline still frees the slots."""
    monkeypatch.setattr(server_module, "TCP_USER_TIMEOUT", None)
    live = serve(fps=15, feed=NOISY, max_video_clients=3, client_send_timeout_s=1.0)
    with reading(WsReader(f"{live.ws_url}{VIDEO}")) as (viewer, dead):
        dead += [dead_ws(live, VIDEO) for _ in range(2)] + [dead_mjpeg(live)]
        assert (in_use(live, "video"), in_use(live, "mjpeg")) == (3, 1)
        assert refusal(live, VIDEO)[0] == 1013

        def dropped(kind: str) -> float:
            return metric(live, "occupancy_api_clients_dropped_total", camera="cam0", kind=kind)

        assert wait_until(lambda: dropped("video") == 2 and dropped("mjpeg") == 1, DEADLINE_S, 0.5)
        assert (in_use(live, "video"), in_use(live, "mjpeg")) == (1, 0)
        before = viewer.received
        assert admitted_ws(live, VIDEO)
        assert wait_until(lambda: viewer.received >= before + 30, DEADLINE_S)
