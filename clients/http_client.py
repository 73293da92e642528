"""``OccupancyClient``: the daemon's HTTP/WebSocket API (``docs/API.md``) from Python.

REST calls go through one ``httpx.Client``; the two WebSockets (``events``, ``video``) are read with
``websockets``' synchronous client, as generators. Every failure is a :class:`ClientError`.

    client = OccupancyClient("http://127.0.0.1:8080", token=None)
    for cam in client.cameras():
        print(cam.id, cam.count)
    with client.events("cam0") as events:
        for event in events:        # CountEvent | StatusEvent
            ...
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from datetime import datetime
from typing import Any
from urllib.parse import quote, urlencode, urlsplit, urlunsplit

import httpx
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from clients.results import (
    Camera,
    ClientError,
    Closable,
    Count,
    Detections,
    Event,
    History,
    VideoInfo,
    parse_event,
    time_param,
)

CLOSE_NORMAL = (1000, 1001)


def _check_base_url(base_url: str) -> str:
    parts = urlsplit(base_url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise ValueError(f"base URL {base_url!r} must look like http://HOST:PORT")
    return base_url.rstrip("/")


class WebSocketStream(Closable):
    """An open API WebSocket as an iterator; ``close()`` (any thread) ends the iteration.

    A server close other than normal raises :class:`ClientError` with the close code as ``status``
    (1008 unauthorized, 4404 unknown camera, 1013 too many clients, 1012 service restart).
    """

    def __init__(self, ws: ClientConnection) -> None:
        self._ws = ws
        self._closed_by_us = False

    def close(self) -> None:
        self._closed_by_us = True
        self._ws.close()

    def messages(self) -> Iterator[str | bytes]:
        """Raw messages: ``str`` for text frames, ``bytes`` for binary frames."""
        try:
            while True:
                yield self._ws.recv()
        except ConnectionClosed as closed:
            if self._closed_by_us:
                return
            frame = closed.rcvd
            code = frame.code if frame is not None else 1006
            if code in CLOSE_NORMAL:
                return
            reason = frame.reason if frame is not None else "connection lost"
            raise ClientError(code, reason or "closed") from None


class EventStream(WebSocketStream):
    """``WS .../events`` as typed events (unknown message types are skipped)."""

    def __iter__(self) -> Iterator[Event]:
        for message in self.messages():
            if isinstance(message, str):
                event = parse_event(json.loads(message))
                if event is not None:
                    yield event


class VideoStream(WebSocketStream):
    """``WS .../video``: the init segment first, then one ``moof``+``mdat`` fragment per frame.

    Iterating yields the binary segments (bytes to append to a file or a SourceBuffer as they
    come). ``info`` holds the latest ``init`` message (codec, size); ``inits`` counts them (a second
    one means the encoder restarted with a new init segment).
    """

    info: VideoInfo | None = None
    inits: int = 0

    def __iter__(self) -> Iterator[bytes]:
        for message in self.messages():
            if isinstance(message, bytes):
                yield message
            else:
                doc = json.loads(message)
                if doc.get("type") == "init":
                    self.info = VideoInfo.from_json(doc)
                    self.inits += 1


class OccupancyClient(Closable):
    """The daemon's HTTP API. ``base_url`` like ``http://127.0.0.1:8080``; ``token`` when auth is on."""

    def __init__(self, base_url: str, token: str | None = None, *, timeout: float = 5.0) -> None:
        self.base_url = _check_base_url(base_url)
        self.token = token
        self.timeout = timeout
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.base_url, headers=headers, timeout=timeout, trust_env=False)

    def close(self) -> None:
        self._http.close()

    # -- REST ---------------------------------------------------------------------------------
    def _get(self, path: str, params: dict[str, Any] | None = None) -> httpx.Response:
        query = {k: v for k, v in (params or {}).items() if v is not None}
        try:
            response = self._http.get(path, params=query)
        except httpx.HTTPError as err:
            raise ClientError(0, f"cannot reach {self.base_url}", str(err) or type(err).__name__) from None
        if response.status_code >= 400:
            status, text = response.status_code, response.text
            raise ClientError.from_reply(status, text, f"HTTP {status}", text[:300])
        return response

    def _json(self, path: str, params: dict[str, Any] | None = None) -> Any:
        return self._get(path, params).json()

    @staticmethod
    def _cam(camera: str) -> str:
        return f"/api/v1/cameras/{quote(camera, safe='')}"

    def health(self) -> dict[str, Any]:
        """``{"status": "ok"|"degraded", "degraded": {...}, "cameras": {id: state}, "uptime_s"}``."""
        doc: dict[str, Any] = self._json("/api/v1/health")
        return doc

    def cameras(self) -> list[Camera]:
        return [Camera.from_json(doc) for doc in self._json("/api/v1/cameras")]

    def camera(self, camera: str) -> Camera:
        return Camera.from_json(self._json(self._cam(camera)))

    def count(self, camera: str) -> Count:
        return Count.from_json(self._json(f"{self._cam(camera)}/count"))

    def detections(self, camera: str) -> Detections:
        return Detections.from_json(self._json(f"{self._cam(camera)}/detections"))

    def history(
        self,
        camera: str,
        since: datetime | float | str | None = None,
        until: datetime | float | str | None = None,
        step: float | None = None,
        limit: int | None = None,
    ) -> History:
        """Counts with ``since <= t < until`` (default: the last hour), ``step`` seconds per bucket."""
        params = {"since": time_param(since), "until": time_param(until), "step": step, "limit": limit}
        return History.from_json(self._json(f"{self._cam(camera)}/history", params))

    def snapshot(self, camera: str) -> bytes:
        """The latest annotated frame as JPEG bytes."""
        return self._get(f"{self._cam(camera)}/snapshot.jpg").content

    # -- WebSockets ---------------------------------------------------------------------------
    def ws_url(self, path: str, **params: str) -> str:
        parts = urlsplit(self.base_url)
        scheme = "wss" if parts.scheme == "https" else "ws"
        if self.token:
            params["token"] = self.token
        return urlunsplit((scheme, parts.netloc, parts.path + path, urlencode(params), ""))

    def _connect(self, url: str) -> ClientConnection:
        try:
            return connect(url, proxy=None, open_timeout=self.timeout, max_size=16 * 1024 * 1024, legacy=True)
        except InvalidStatus as err:
            raise ClientError(err.response.status_code, "websocket handshake refused") from None
        except (OSError, InvalidHandshake, TimeoutError) as err:
            raise ClientError(0, f"cannot reach {self.base_url}", str(err) or type(err).__name__) from None

    def events(self, camera: str, *, detections: bool = True) -> EventStream:
        """``WS .../events``: the current status and latest count first, then each as it happens."""
        params = {} if detections else {"detections": "false"}
        return EventStream(self._connect(self.ws_url(f"{self._cam(camera)}/events", **params)))

    def video(self, camera: str) -> VideoStream:
        """``WS .../video``: fragmented-MP4 segments (init segment first); see :class:`VideoStream`."""
        return VideoStream(self._connect(self.ws_url(f"{self._cam(camera)}/video")))
