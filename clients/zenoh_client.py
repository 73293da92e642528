"""``ZenohOccupancyClient``: the daemon's Zenoh keys from Python, without the daemon's code.

Keys (``{prefix}`` is ``occupancy`` by default):

- ``{prefix}/{camera}/count``: JSON count document per detection pass; a queryable answers the latest;
- ``{prefix}/{camera}/status``: JSON camera state changes;
- ``{prefix}/{camera}/history``: queryable, ``?since=..;until=..;step=..;limit=..`` -> one JSON
  document like ``GET /api/v1/cameras/{id}/history``; a bad parameter is an error reply;
- ``{prefix}/{camera}/video``: one H.264 Annex-B access unit per sample with a 26-byte attachment,
  little-endian ``struct`` ``"<BBqQd"``: version (1), flags (bit 0 keyframe), pts (1/90000 s),
  sequence, wall-clock timestamp (epoch s). Trailing bytes are ignored (later versions append).
  :mod:`clients.wire` defines it, for the daemon too.

    with ZenohOccupancyClient(connect=["tcp/127.0.0.1:7447"]) as zc:
        print(zc.latest_count("cam0"))
"""

from __future__ import annotations

import contextlib
import json
import queue
import threading
from collections.abc import Callable, Iterator, Sequence
from datetime import datetime
from typing import Any, TypeVar

import zenoh

from clients.results import (
    ClientError,
    Closable,
    Count,
    CountEvent,
    History,
    StatusEvent,
    VideoSample,
    parse_count_event,
    parse_status_event,
    time_param,
)
from clients.wire import decode_video_attachment

E = TypeVar("E")


def parse_video_attachment(camera: str, data: bytes, attachment: bytes) -> VideoSample:
    """An access unit and its attachment -> :class:`VideoSample`; ``ValueError`` when malformed."""
    att = decode_video_attachment(attachment)
    return VideoSample(camera, data, att.pts, att.keyframe, att.sequence, att.timestamp)


def _camera_of(key: str, prefix: str) -> str:
    rest = key[len(prefix) + 1 :] if key.startswith(prefix + "/") else key
    return rest.split("/", 1)[0]


class _Pump:
    """One Python thread that drains every subscription's zenoh ring channel and delivers its samples.

    zenoh-python can run a Python callback on one of zenoh's own threads, but a process that then
    exits with a subscription still declared hangs (measured: 10 of 10 exits under a stream of
    counts), and a blocking ``recv()`` on a Python thread aborts the interpreter at exit. Polling with
    ``try_recv`` from a daemon thread of ours does neither: every 5 ms while samples flow, backing off
    to 50 ms when idle. Deliveries run on this thread, one subscription at a time; after
    ``remove`` returns, that subscription gets no more.
    """

    ACTIVE_S, IDLE_S = 0.005, 0.05

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._subs: dict[int, tuple[Any, Callable[[zenoh.Sample], None]]] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def add(self, subscriber: Any, deliver: Callable[[zenoh.Sample], None]) -> None:
        with self._lock:
            self._subs[id(subscriber)] = (subscriber, deliver)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="zenoh-client-pump", daemon=True)
                self._thread.start()

    def remove(self, subscriber: Any) -> None:
        with self._lock:
            self._subs.pop(id(subscriber), None)

    def stop(self) -> None:
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)

    def _drain(self) -> bool:
        busy = False
        for key in list(self._subs):
            with self._lock:
                entry = self._subs.get(key)
                if entry is None:
                    continue
                subscriber, deliver = entry
                for _ in range(1024):  # bounded, so one busy key cannot starve the others
                    try:
                        sample = subscriber.try_recv()
                    except Exception:  # undeclared or its session closed
                        self._subs.pop(key, None)
                        break
                    if sample is None:
                        break
                    busy = True
                    deliver(sample)
        return busy

    def _run(self) -> None:
        wait = self.ACTIVE_S
        while not self._stop.wait(wait):
            wait = self.ACTIVE_S if self._drain() else min(wait * 2, self.IDLE_S)


class Subscription(Closable):
    """A declared subscriber whose samples the client's pump delivers; ``close()`` undeclares it."""

    def __init__(self, subscriber: Any, pump: _Pump, deliver: Callable[[zenoh.Sample], None]) -> None:
        self._subscriber = subscriber
        self._pump = pump
        pump.add(subscriber, deliver)

    def close(self) -> None:
        self._pump.remove(self._subscriber)
        with contextlib.suppress(Exception):  # the session is already closed
            self._subscriber.undeclare()


class VideoSubscription(Subscription):
    """Video samples of one camera, bounded: when the reader falls behind, the oldest are dropped.

    Iterate for :class:`VideoSample` objects; iteration ends after ``close()`` or when no sample came
    for ``idle_timeout`` seconds (None: wait forever). ``dropped`` counts samples lost to the bound,
    ``malformed`` those with a bad attachment.
    """

    def __init__(
        self,
        session: zenoh.Session,
        pump: _Pump,
        key: str,
        camera: str,
        *,
        maxsize: int,
        idle_timeout: float | None,
    ):
        self._queue: queue.Queue[VideoSample | None] = queue.Queue(maxsize)
        self._camera = camera
        self._idle_timeout = idle_timeout
        self._lock = threading.Lock()
        self.dropped = 0
        self.malformed = 0
        subscriber = session.declare_subscriber(key, zenoh.handlers.RingChannel(maxsize))
        super().__init__(subscriber, pump, self._on_sample)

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


class ZenohOccupancyClient(Closable):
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
        # A peer would otherwise listen on every interface (zenoh's default tcp/[::]:0); a viewer
        # needs no listener reachable from the network.
        conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"] if mode == "peer" else []))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(scouting)))
        self._pump = _Pump()
        try:
            self.session = zenoh.open(conf)
        except Exception as err:
            where = ", ".join(connect) or "the network"
            raise ClientError(
                0, f"cannot open a zenoh session to {where}", str(err).split(" at /", 1)[0]
            ) from None

    def close(self) -> None:
        self._pump.stop()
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
                raise ClientError.from_reply(400, text, "error reply", text)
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
        """Call ``callback`` with each count of ``camera`` (or all).

        Callbacks run on the client's one delivery thread (not zenoh's), in arrival order per
        subscription; return quickly. If they fall 256 samples behind, the oldest are dropped.
        """

        return self._subscribe_json(self.key(camera, "count"), parse_count_event, callback)

    def subscribe_status(self, callback: Callable[[StatusEvent], None], camera: str = "*") -> Subscription:
        """Call ``callback`` with each camera state change of ``camera`` (or all); as subscribe_counts."""
        return self._subscribe_json(self.key(camera, "status"), parse_status_event, callback)

    def _subscribe_json(
        self, key: str, parse: Callable[[Any], E], callback: Callable[[E], None]
    ) -> Subscription:
        """Deliver ``parse(JSON payload)`` of each sample on ``key`` to ``callback``; skip malformed ones."""

        def deliver(sample: zenoh.Sample) -> None:
            try:
                event = parse(json.loads(sample.payload.to_string()))
            except (ValueError, KeyError, TypeError):
                return
            callback(event)

        subscriber = self.session.declare_subscriber(key, zenoh.handlers.RingChannel(256))
        return Subscription(subscriber, self._pump, deliver)

    def video_samples(
        self, camera: str, *, maxsize: int = 256, idle_timeout: float | None = None
    ) -> VideoSubscription:
        """Subscribe to ``{prefix}/{camera}/video``; iterate the result for :class:`VideoSample`."""
        return VideoSubscription(
            self.session,
            self._pump,
            self.key(camera, "video"),
            camera,
            maxsize=maxsize,
            idle_timeout=idle_timeout,
        )

    def camera_of(self, key: str) -> str:
        """``"occupancy/cam0/count"`` -> ``"cam0"``."""
        return _camera_of(key, self.prefix)
