"""``ZenohOccupancyClient``: the daemon's Zenoh keys from Python, without the daemon's code.

Keys (``{prefix}`` is ``occupancy`` by default):

- ``{prefix}/{camera}/count``: JSON count document per detection pass; a queryable answers the latest;
- ``{prefix}/{camera}/status``: JSON camera state changes;
- ``{prefix}/{camera}/history``: queryable, ``?since=..;until=..;step=..;limit=..`` -> one JSON
  document like ``GET /api/v1/cameras/{id}/history``; a bad parameter is an error reply;
- ``{prefix}/{camera}/video``: one H.264 Annex-B access unit per sample with a 26-byte attachment,
  little-endian ``struct`` ``"<BBqQd"``: version (1), flags (bit 0 keyframe), pts (1/90000 s),
  sequence, wall-clock timestamp (epoch s). Trailing bytes are ignored (later versions append).

    with ZenohOccupancyClient(connect=["tcp/127.0.0.1:7447"]) as zc:
        print(zc.latest_count("cam0"))
"""

from __future__ import annotations

import contextlib
import json
import queue
import struct
import threading
from collections.abc import Callable, Iterator, Sequence
from datetime import datetime
from types import TracebackType
from typing import Any, Self

import zenoh

from clients.results import (
    ClientError,
    Count,
    CountEvent,
    History,
    StatusEvent,
    VideoSample,
    parse_count_event,
    parse_status_event,
    time_param,
)

VIDEO_ATTACHMENT = struct.Struct("<BBqQd")
VIDEO_ATTACHMENT_VERSION = 1
FLAG_KEYFRAME = 0x01


def parse_video_attachment(camera: str, data: bytes, attachment: bytes) -> VideoSample:
    """An access unit and its attachment -> :class:`VideoSample`; ``ValueError`` when malformed."""
    if len(attachment) < VIDEO_ATTACHMENT.size:
        raise ValueError(f"video attachment has {len(attachment)} bytes, expected {VIDEO_ATTACHMENT.size}")
    version, flags, pts, sequence, timestamp = VIDEO_ATTACHMENT.unpack_from(attachment)
    if version != VIDEO_ATTACHMENT_VERSION:
        raise ValueError(f"video attachment version {version} is not supported")
    return VideoSample(camera, data, pts, bool(flags & FLAG_KEYFRAME), sequence, timestamp)


def _camera_of(key: str, prefix: str) -> str:
    rest = key[len(prefix) + 1 :] if key.startswith(prefix + "/") else key
    return rest.split("/", 1)[0]


class Subscription:
    """A declared subscriber; ``close()`` undeclares it."""

    def __init__(self, subscriber: Any) -> None:
        self._subscriber = subscriber

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        with contextlib.suppress(Exception):  # the session is already closed
            self._subscriber.undeclare()


class VideoSubscription(Subscription):
    """Video samples of one camera, bounded: when the reader falls behind, the oldest are dropped.

    Iterate for :class:`VideoSample` objects; iteration ends after ``close()`` or when no sample came
    for ``idle_timeout`` seconds (None: wait forever). ``dropped`` counts samples lost to the bound,
    ``malformed`` those with a bad attachment.
    """

    def __init__(
        self, session: zenoh.Session, key: str, camera: str, *, maxsize: int, idle_timeout: float | None
    ):
        self._queue: queue.Queue[VideoSample | None] = queue.Queue(maxsize)
        self._camera = camera
        self._idle_timeout = idle_timeout
        self._lock = threading.Lock()
        self.dropped = 0
        self.malformed = 0
        super().__init__(session.declare_subscriber(key, self._on_sample))

    def _on_sample(self, sample: zenoh.Sample) -> None:
        attachment = sample.attachment
        try:
            item = parse_video_attachment(
                self._camera,
                sample.payload.to_bytes(),
                attachment.to_bytes() if attachment is not None else b"",
            )
        except ValueError:
            self.malformed += 1
            return
        with self._lock:
            while True:
                try:
                    self._queue.put_nowait(item)
                    return
                except queue.Full:
                    try:
                        self._queue.get_nowait()
                        self.dropped += 1
                    except queue.Empty:
                        pass

    def close(self) -> None:
        super().close()
        with self._lock:
            try:
                self._queue.put_nowait(None)
            except queue.Full:
                self._queue.get_nowait()
                self._queue.put_nowait(None)

    def __iter__(self) -> Iterator[VideoSample]:
        while True:
            try:
                item = self._queue.get(timeout=self._idle_timeout)
            except queue.Empty:
                return
            if item is None:
                return
            yield item


class ZenohOccupancyClient:
    """A Zenoh session (``mode`` client by default) connected to ``connect`` endpoints.

    ``connect`` like ``["tcp/127.0.0.1:7447"]`` (a router or the daemon's listen endpoint);
    multicast scouting is off unless ``scouting`` is true. Use as a context manager or ``close()``.
    """

    def __init__(
        self,
        connect: Sequence[str] = (),
        *,
        prefix: str = "occupancy",
        mode: str = "client",
        scouting: bool = False,
        timeout: float = 3.0,
    ) -> None:
        if mode not in ("client", "peer"):
            raise ValueError(f"mode {mode!r} must be 'client' or 'peer'")
        if mode == "client" and not connect:
            raise ValueError("a client session needs at least one connect endpoint, e.g. tcp/127.0.0.1:7447")
        if not prefix or any(c in prefix for c in "*$?#") or prefix.startswith("/") or prefix.endswith("/"):
            raise ValueError(f"key prefix {prefix!r} must be a plain key without wildcards or edge '/'")
        self.prefix = prefix
        self.timeout = timeout
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(mode))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(scouting)))
        try:
            self.session = zenoh.open(conf)
        except Exception as err:
            where = ", ".join(connect) or "the network"
            raise ClientError(
                0, f"cannot open a zenoh session to {where}", str(err).split(" at /", 1)[0]
            ) from None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.session.close()

    def key(self, camera: str, leaf: str) -> str:
        return f"{self.prefix}/{camera}/{leaf}"

    # -- queries ------------------------------------------------------------------------------
    def _query(self, selector: str, timeout: float | None) -> list[Any]:
        """The ``ok`` payloads (parsed JSON) of every reply; an error reply raises ClientError."""
        docs: list[Any] = []
        for reply in self.session.get(selector, timeout=timeout or self.timeout):
            if reply.ok is not None:
                docs.append(json.loads(reply.ok.payload.to_string()))
            else:
                text = reply.err.payload.to_string() if reply.err is not None else ""
                try:
                    doc = json.loads(text)
                except ValueError:
                    doc = {"error": "error reply", "detail": text}
                raise ClientError(400, str(doc.get("error", "error reply")), str(doc.get("detail", "")))
        return docs

    def latest_counts(self, *, timeout: float | None = None) -> list[Count]:
        """The latest count of every camera that answers ``{prefix}/*/count``, sorted by camera."""
        docs = self._query(self.key("*", "count"), timeout)
        return sorted((Count.from_json(d) for d in docs), key=lambda c: c.camera)

    def latest_count(self, camera: str, *, timeout: float | None = None) -> Count:
        """The latest count of ``camera`` from its queryable; ClientError 404 when nothing answers."""
        docs = self._query(self.key(camera, "count"), timeout)
        if not docs:
            raise ClientError(404, "no reply", f"nothing answered {self.key(camera, 'count')}")
        return Count.from_json(docs[0])

    def history(
        self,
        camera: str,
        since: datetime | float | str | None = None,
        until: datetime | float | str | None = None,
        step: float | None = None,
        limit: int | None = None,
        *,
        timeout: float | None = None,
    ) -> History:
        """Counts with ``since <= t < until`` (default the last hour) from the history queryable."""
        params = {"since": time_param(since), "until": time_param(until), "step": step, "limit": limit}
        text = ";".join(f"{k}={v}" for k, v in params.items() if v is not None)
        selector = self.key(camera, "history") + (f"?{text}" if text else "")
        docs = self._query(selector, timeout)
        if not docs:
            raise ClientError(404, "no reply", f"nothing answered {self.key(camera, 'history')}")
        return History.from_json(docs[0])

    # -- subscriptions ------------------------------------------------------------------------
    def subscribe_counts(self, callback: Callable[[CountEvent], None], camera: str = "*") -> Subscription:
        """Call ``callback`` (on a Zenoh thread: return quickly) with each count of ``camera`` (or all)."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                event = parse_count_event(json.loads(sample.payload.to_string()))
            except (ValueError, KeyError, TypeError):
                return
            callback(event)

        return Subscription(self.session.declare_subscriber(self.key(camera, "count"), on_sample))

    def subscribe_status(self, callback: Callable[[StatusEvent], None], camera: str = "*") -> Subscription:
        """Call ``callback`` with each camera state change of ``camera`` (or all)."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                event = parse_status_event(json.loads(sample.payload.to_string()))
            except (ValueError, KeyError, TypeError):
                return
            callback(event)

        return Subscription(self.session.declare_subscriber(self.key(camera, "status"), on_sample))

    def video_samples(
        self, camera: str, *, maxsize: int = 256, idle_timeout: float | None = None
    ) -> VideoSubscription:
        """Subscribe to ``{prefix}/{camera}/video``; iterate the result for :class:`VideoSample`."""
        return VideoSubscription(
            self.session, self.key(camera, "video"), camera, maxsize=maxsize, idle_timeout=idle_timeout
        )

    def camera_of(self, key: str) -> str:
        """``"occupancy/cam0/count"`` -> ``"cam0"``."""
        return _camera_of(key, self.prefix)
