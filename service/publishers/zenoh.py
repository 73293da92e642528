"""``ZenohPublisher``: the daemon's counts, detections, status and H.264 video over Eclipse Zenoh.

Keys, with ``prefix`` = ``ZenohConfig.key_prefix`` (default ``occupancy``):

- ``{prefix}/{camera}/count`` - ``CountSnapshot.count_json()`` (``application/json``), one per
  detection pass; also a queryable answering the latest count.
- ``{prefix}/{camera}/detections`` - ``CountSnapshot.detections_json()`` per detection pass.
- ``{prefix}/{camera}/zones/{zone}/count`` - ``{"v", "camera", "timestamp", "frame", "zone", "count",
  "mean_dwell_s", "max_dwell_s", "track_ids"}`` per pass of a camera with zones (``cameras[].zones``).
- ``{prefix}/{camera}/lines/{line}`` - ``{"v", "camera", "timestamp", "frame", "line", "in", "out",
  "crossings"}`` per pass of a camera with counting lines (in/out totals, this pass's crossings).
- ``{prefix}/{camera}/status`` - ``CameraStatus.to_json()`` on each state change.
- ``{prefix}/{camera}/video`` - one H.264 Annex-B access unit per sample (``video/h264``), SPS and
  PPS before every keyframe; the attachment (26 bytes, little-endian) is described in
  :mod:`service.publishers.zenoh_wire`.
- ``{prefix}/{camera}/history`` - queryable: ``?since=..;until=..;step=..;limit=..`` (epoch seconds
  or ISO 8601), reply described in :mod:`service.publishers.zenoh_wire`.
- ``{prefix}/{camera}/zones/{zone}/history`` - queryable (one per camera on ``zones/*/history``):
  ``?since=..;until=..;limit=..``; the reply is the document of
  ``GET /api/v1/cameras/{id}/zones/{zone}/history`` (the visits that ended in the range and the
  summary: visits, mean and longest dwell, ``truncated``). A query naming a zone the camera does
  not have gets the error ``unknown_zone``; a wildcard (``zones/*/history``) gets one reply per
  configured zone it matches.
- ``{prefix}/{camera}/lines/{line}/history`` - the same for counting lines (``lines/*/history``):
  the document of ``GET /api/v1/cameras/{id}/lines/{line}/history`` (the crossings in the range, the
  in/out totals within it, ``truncated``); ``unknown_line`` for a line the camera does not have.
  Errors of all three history queryables: ``bad_parameter``, ``history_unavailable`` (no store, or
  the read failed), as ``{"v", "error", "detail"}`` in ``reply_err``.

Threads: the hub calls this module's listeners on the pipeline's threads; they only drop the item
into a bounded buffer (latest-per-camera for counts and detections, drop-oldest FIFOs for status and
video) and return. A *state* thread puts counts, detections and status with ``BLOCK`` (reliable,
priority ``DATA_HIGH``); a *video* thread puts access units with ``DROP`` and ``express`` (no
batching), priority ``DATA``; a *queries* thread answers the queryables (latest count; count, zone
and line history from SQLite) out of zenoh's bounded ring channels (16 queries each), so no zenoh
thread ever runs Python code. A subscriber that is slow, dead or behind a congested link can stall
at most these threads, never a camera.

Reconnection: the session is opened by :class:`~service.publishers.zenoh_session.SessionKeeper`,
which retries with backoff while no router is reachable and notices new neighbours (a restarted
router has a new id). Then, and also 1 s and 3 s later (so that subscribers that reconnect through
the same router have re-declared their interest), and every ``republish_s`` seconds, the latest
count and status of every camera are published again. A repeated count carries the same
``frame`` and ``timestamp`` as the original: subscribers can tell it apart.

Link state: the keeper's :class:`~service.types.ZenohLink` goes to ``hub.zenoh_link`` (``/metrics``)
and, while it is not up (the session cannot open, or configured connect endpoints have no router or
peer), ``hub.degraded["zenoh"]`` says why (health).
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from clients.wire import encode_video_attachment
from service.config.model import ZenohConfig
from service.hub import CameraHub, Hub, Unsubscribe
from service.publishers.buffers import DropOldest, LatestMailbox
from service.publishers.zenoh_session import KeptSession, SessionKeeper, session_config
from service.publishers.zenoh_wire import (
    BadQuery,
    error_document,
    history_document,
    parse_history_request,
    parse_range_request,
)
from service.store.events import line_history_document, zone_history_document
from service.types import (
    CameraId,
    CameraStatus,
    CountingStatus,
    CountSnapshot,
    HistoryReader,
    VideoSample,
    ZenohLink,
    iso_utc,
)

log = logging.getLogger(__name__)

REPUBLISH_AFTER_CONNECT_S = (0.0, 1.0, 3.0)
QUERYABLES = ("count", "history", "zones/*/history", "lines/*/history")
"""Each camera's queryables (key suffixes); the zone and line ones answer for every configured id."""


def _json(doc: dict[str, object]) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()


class ZenohPublisher(KeptSession):
    """Publish a hub's cameras over Zenoh (see the module docstring for keys and threads).

    ``start()`` returns at once; the session opens in the background. ``close()`` returns within
    about ``close_timeout_s`` seconds. ``stats()`` gives counters for metrics and tests.
    """

    def __init__(
        self,
        hub: Hub,
        config: ZenohConfig,
        history: HistoryReader | None = None,
        *,
        video_buffer: int = 8,
        republish_s: float = 5.0,
        retry_initial_s: float = 0.5,
        retry_max_s: float = 5.0,
        close_timeout_s: float = 3.0,
    ) -> None:
        self.hub = hub
        self.config = config
        self.history = history
        self.prefix = config.key_prefix
        self.republish_s = republish_s
        self.close_timeout_s = close_timeout_s
        self._stop = threading.Event()
        self._state_wake = threading.Event()
        self._video_wake = threading.Event()
        self._state: LatestMailbox[tuple[str, CameraId], CountSnapshot] = LatestMailbox(self._state_wake)
        self._status: DropOldest[CameraStatus] = DropOldest(64, self._state_wake)
        self._video: DropOldest[VideoSample] = DropOldest(video_buffer, self._video_wake)
        self._publishers: dict[tuple[str, CameraId], zenoh.Publisher] = {}
        self._queryables: list[tuple[str, CameraId, Any]] = []
        self._unsubscribe: list[Unsubscribe] = []
        self._threads: list[threading.Thread] = []
        self._republish_at: list[float] = []
        self._republish_lock = threading.Lock()
        self._keeper = SessionKeeper(
            lambda: session_config(config),
            name="zenoh-publisher",
            on_open=self._declare,
            on_neighbours=self._schedule_republish,
            on_link=self._on_link,
            expect_link=config.connect,
            retry_initial_s=retry_initial_s,
            retry_max_s=retry_max_s,
        )
        self._counters = {
            "counts_published": 0,
            "detections_published": 0,
            "status_published": 0,
            "video_published": 0,
            "video_dropped_unconnected": 0,
            "republished": 0,
            "put_errors": 0,
            "count_queries": 0,
            "history_queries": 0,
            "zone_history_queries": 0,
            "line_history_queries": 0,
        }
        self._started = False

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> ZenohPublisher:
        """Subscribe to the hub and start the threads; never blocks on the network."""
        if self._started:
            raise RuntimeError("ZenohPublisher already started")
        self._started = True
        for cam in self.hub.cameras():
            self._unsubscribe.append(cam.counts.subscribe(self._on_count, replay_latest=True))
            self._unsubscribe.append(cam.status.subscribe(self._status.put, replay_latest=True))
            self._unsubscribe.append(cam.counting.subscribe(functools.partial(self._on_counting, cam)))
            if self.config.publish_video:
                self._unsubscribe.append(cam.video.subscribe(self._video.put))
        for name, target in (
            ("zenoh-state", self._state_loop),
            ("zenoh-video", self._video_loop),
            ("zenoh-queries", self._query_loop),
        ):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        self._keeper.start()
        return self

    def close(self) -> None:
        """Stop listening, stop the threads and close the session (bounded by ``close_timeout_s``)."""
        deadline = time.monotonic() + self.close_timeout_s
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe.clear()
        self._stop.set()
        self._state_wake.set()
        self._video_wake.set()
        for thread in self._threads:
            thread.join(max(0.05, min(1.0, deadline - time.monotonic())))
        self._keeper.close(max(0.1, deadline - time.monotonic()))
        self._publishers.clear()
        self._queryables.clear()

    @property
    def session(self) -> zenoh.Session | None:
        return self._keeper.session

    def wait_open(self, timeout: float) -> bool:
        return self._keeper.opened.wait(timeout)

    def stats(self) -> dict[str, int]:
        """Counters: published per kind, drops (buffers and while unconnected), errors, queries."""
        return {
            **self._counters,
            "counts_coalesced": self._state.replaced,
            "status_dropped": self._status.dropped,
            "video_dropped": self._video.dropped,
            "session_open_attempts": self._keeper.open_attempts,
            "session_open_failures": self._keeper.open_failures,
            "neighbour_changes": self._keeper.neighbour_changes,
        }

    @property
    def link(self) -> ZenohLink:
        """The session's link state (also in ``hub.zenoh_link``)."""
        return self._keeper.link

    def _on_link(self, link: ZenohLink) -> None:
        """Keeper thread: publish the link state on the hub; a link not up degrades health."""
        self.hub.zenoh_link = link
        problem = link.problem
        if problem is None:
            self.hub.degraded.pop("zenoh", None)
        else:
            self.hub.degraded["zenoh"] = problem

    # -- hub listeners (the pipeline's threads: return at once) --------------------------------
    def _on_count(self, snapshot: CountSnapshot) -> None:
        self._state.put(("count", snapshot.camera), snapshot)
        self._state.put(("detections", snapshot.camera), snapshot)
        if snapshot.zones or snapshot.lines:
            self._state.put(("analytics", snapshot.camera), snapshot)

    # -- session setup (keeper thread) ---------------------------------------------------------
    def _key(self, camera: CameraId, kind: str) -> str:
        return f"{self.prefix}/{camera}/{kind}"

    def _declare(self, session: zenoh.Session) -> None:
        json_enc = zenoh.Encoding.APPLICATION_JSON
        publishers: dict[tuple[str, CameraId], zenoh.Publisher] = {}
        for camera in self.hub.ids():
            for kind, priority in (
                ("count", zenoh.Priority.DATA_HIGH),
                ("status", zenoh.Priority.DATA_HIGH),
                ("detections", zenoh.Priority.DATA),
            ):
                publishers[(kind, camera)] = session.declare_publisher(
                    self._key(camera, kind),
                    encoding=json_enc,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    priority=priority,
                )
            if self.config.publish_video:
                publishers[("video", camera)] = session.declare_publisher(
                    self._key(camera, "video"),
                    encoding=zenoh.Encoding.VIDEO_H264,
                    congestion_control=zenoh.CongestionControl.DROP,
                    priority=zenoh.Priority.DATA,
                    express=True,
                )
            for kind in QUERYABLES:  # Rust-side channels drained by our own thread
                queryable = session.declare_queryable(self._key(camera, kind), zenoh.handlers.RingChannel(16))
                self._queryables.append((kind, camera, queryable))
        self._publishers = publishers
        self._state_wake.set()

    # -- publishing (own threads) ----------------------------------------------------------------
    def _put(self, kind: str, camera: CameraId, payload: bytes, attachment: bytes | None = None) -> bool:
        publisher = self._publishers.get((kind, camera))
        if publisher is None:
            return False
        try:
            if attachment is None:
                publisher.put(payload)
            else:
                publisher.put(payload, attachment=attachment)
        except Exception as err:
            self._counters["put_errors"] += 1
            log.debug("zenoh put on %s failed: %s", self._key(camera, kind), err)
            return False
        return True

    def _state_loop(self) -> None:
        next_heartbeat = time.monotonic() + self.republish_s if self.republish_s > 0 else float("inf")
        while not self._stop.is_set():
            self._state_wake.wait(0.25)
            self._state_wake.clear()
            if self._stop.is_set():
                return
            if not self._publishers:
                continue  # not open yet: the mailbox keeps the latest, the status FIFO is bounded
            now = time.monotonic()
            if now >= next_heartbeat or self._republish_due(now):
                next_heartbeat = now + self.republish_s if self.republish_s > 0 else float("inf")
                self._queue_latest()
            for status in self._status.take_all():
                if self._put("status", status.camera, _json(self._status_doc(status))):
                    self._counters["status_published"] += 1
            for (kind, camera), snapshot in self._state.take_all():
                if kind == "count":
                    if self._put("count", camera, _json(snapshot.count_json())):
                        self._counters["counts_published"] += 1
                elif kind == "analytics":
                    self._put_analytics(camera, snapshot)
                elif self._put("detections", camera, _json(snapshot.detections_json())):
                    self._counters["detections_published"] += 1

    def _on_counting(self, cam: CameraHub, _counting: CountingStatus) -> None:
        """The camera's counting changed: its status goes out again with the new ``counting``."""
        status = cam.status.latest
        if status is not None:
            self._status.put(status)

    def _status_doc(self, status: CameraStatus) -> dict[str, object]:
        """``CameraStatus.to_json()`` with the camera's ``counting`` object (as the HTTP API shows it)."""
        doc = status.to_json()
        cam = self.hub.get(status.camera)
        counting = cam.counting.latest if cam is not None else None
        if counting is not None:
            doc["counting"] = counting.to_json()
        return doc

    def _put_analytics(self, camera: CameraId, snapshot: CountSnapshot) -> None:
        """Each zone's and line's figures on its own key (``zones/{zone}/count``, ``lines/{line}``)."""
        session = self.session
        if session is None:
            return
        head = {"v": 1, "camera": camera, "timestamp": iso_utc(snapshot.timestamp), "frame": snapshot.frame}
        docs = [(f"zones/{z.zone}/count", z.to_json()) for z in snapshot.zones]
        docs += [(f"lines/{line.line}", line.to_json()) for line in snapshot.lines]
        for kind, doc in docs:
            try:
                session.put(
                    self._key(camera, kind), _json({**head, **doc}), encoding=zenoh.Encoding.APPLICATION_JSON
                )
            except Exception as err:
                self._counters["put_errors"] += 1
                log.debug("zenoh put on %s failed: %s", self._key(camera, kind), err)

    def _schedule_republish(self) -> None:
        now = time.monotonic()
        with self._republish_lock:
            self._republish_at = sorted([*self._republish_at, *(now + d for d in REPUBLISH_AFTER_CONNECT_S)])
        self._state_wake.set()

    def _republish_due(self, now: float) -> bool:
        with self._republish_lock:
            due = [t for t in self._republish_at if t <= now]
            self._republish_at = [t for t in self._republish_at if t > now]
        return bool(due)

    def _queue_latest(self) -> None:
        """Queue every camera's latest count and status again (after a reconnect, and as heartbeat)."""
        for cam in self.hub.cameras():
            snapshot, status = cam.counts.latest, cam.status.latest
            if snapshot is not None:
                self._state.put(("count", cam.info.id), snapshot)
                self._counters["republished"] += 1
            if status is not None:
                self._status.put(status)

    def _video_loop(self) -> None:
        while not self._stop.is_set():
            self._video_wake.wait(0.25)
            self._video_wake.clear()
            samples = self._video.take_all()
            if not samples:
                continue
            if not self._publishers:
                self._counters["video_dropped_unconnected"] += len(samples)
                continue
            for sample in samples:
                if self._put("video", sample.camera, sample.data, encode_video_attachment(sample)):
                    self._counters["video_published"] += 1

    # -- queryables (own thread) -----------------------------------------------------------------
    # Queries wait in zenoh's ring channels and are answered from this thread: no zenoh thread ever
    # calls into Python (a callback caught by interpreter shutdown aborts the process).
    def _query_loop(self) -> None:
        answers: dict[str, Callable[[CameraId, zenoh.Query], None]] = {
            "count": self._answer_count,
            "history": self._answer_history,
            "zones/*/history": lambda camera, query: self._answer_figure_history(camera, query, "zone"),
            "lines/*/history": lambda camera, query: self._answer_figure_history(camera, query, "line"),
        }
        while not self._stop.wait(0.02):
            for kind, camera, queryable in list(self._queryables):
                for _ in range(16):
                    try:
                        query = queryable.try_recv()
                    except Exception:  # undeclared: the session is closing
                        break
                    if query is None:
                        break
                    try:
                        answers[kind](camera, query)
                    except Exception as err:
                        log.exception("answering a %s query failed", kind)
                        with contextlib.suppress(Exception):
                            query.reply_err(_json(error_document("internal", str(err))))
                    finally:
                        query.drop()

    def _answer_count(self, camera: CameraId, query: zenoh.Query) -> None:
        self._counters["count_queries"] += 1
        cam = self.hub.get(camera)
        snapshot = cam.counts.latest if cam is not None else None
        if snapshot is None:
            query.reply_err(_json(error_document("no_count", f"{camera}: no count yet")))
        else:
            query.reply(
                self._key(camera, "count"),
                _json(snapshot.count_json()),
                encoding=zenoh.Encoding.APPLICATION_JSON,
            )

    def _answer_history(self, camera: CameraId, query: zenoh.Query) -> None:
        self._counters["history_queries"] += 1
        try:
            request = parse_history_request(_parameters(query))
        except BadQuery as err:
            query.reply_err(_json(error_document("bad_parameter", str(err))))
            return
        if self.history is None:
            query.reply_err(_json(error_document("history_unavailable", "the history store is disabled")))
            return
        try:
            points = self.history.query(camera, request.since, request.until, request.step, request.limit)
        except Exception as err:
            query.reply_err(_json(error_document("history_unavailable", f"{camera}: {err}")))
            return
        query.reply(
            self._key(camera, "history"),
            _json(history_document(camera, request, points)),
            encoding=zenoh.Encoding.APPLICATION_JSON,
        )

    def _answer_figure_history(self, camera: CameraId, query: zenoh.Query, figure: str) -> None:
        """A zone's (``figure`` ``"zone"``) or line's (``"line"``) history: one reply per configured
        id that the query's key matches; ``unknown_zone``/``unknown_line`` when the key names one
        the camera does not have (a wildcard that matches none gets no reply)."""
        self._counters[f"{figure}_history_queries"] += 1
        cam = self.hub.get(camera)
        configured = () if cam is None else cam.info.zones if figure == "zone" else cam.info.lines
        asked = query.key_expr
        keys = {f: self._key(camera, f"{figure}s/{f}/history") for f in configured}
        matched = [f for f, key in keys.items() if asked.intersects(zenoh.KeyExpr(key))]
        if not matched:
            if "*" not in str(asked):  # one concrete key: {prefix}/{camera}/{figure}s/{id}/history
                name = str(asked).split("/")[-2]
                query.reply_err(
                    _json(error_document(f"unknown_{figure}", f"camera {camera!r} has no {figure} {name!r}"))
                )
            return
        try:
            request = parse_range_request(_parameters(query))
        except BadQuery as err:
            query.reply_err(_json(error_document("bad_parameter", str(err))))
            return
        history = self.history
        if history is None:
            query.reply_err(_json(error_document("history_unavailable", "the history store is disabled")))
            return
        for name in matched:
            try:
                if figure == "zone":
                    visits = history.zone_visits(camera, name, request.since, request.until, request.limit)
                    doc = zone_history_document(camera, name, request.since, request.until, visits)
                else:
                    found = history.line_crossings(camera, name, request.since, request.until, request.limit)
                    doc = line_history_document(camera, name, request.since, request.until, found)
            except Exception as err:
                query.reply_err(_json(error_document("history_unavailable", f"{camera}: {err}")))
                return
            query.reply(keys[name], _json(doc), encoding=zenoh.Encoding.APPLICATION_JSON)


def _parameters(query: zenoh.Query) -> dict[str, str]:
    """The query's ``?a=1;b=2`` parameters as a dict."""
    pairs: Any = query.parameters  # iterable of (key, value); the stub says list
    return {str(k): str(v) for k, v in pairs}
