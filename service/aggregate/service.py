"""``Aggregator``: counts in from ``{prefix}/*/count``, totals out on ``{prefix}/_total/{group}``.

Threads: the session keeper (opens the session with backoff, see
``service.publishers.zenoh_session``) and one *totals* thread. Zenoh delivers samples, queries and
query replies into its own ring channels; the totals thread drains them every 20 ms (so no zenoh
thread ever runs Python code: a callback caught by interpreter shutdown aborts the process),
recomputes every group on a new count and at least four times a second (so a camera turning stale
is noticed without any message), and publishes a group's document when it changed and at least
every ``republish_s`` seconds (reliable, ``BLOCK``). On every new neighbour (first connection, a
restarted router) it asks the daemons' ``{prefix}/*/count`` queryables for their latest counts, so
totals are complete at once instead of after the next detection pass.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

import zenoh

from service.aggregate.config import AggregateConfig
from service.aggregate.totals import Latest, change_key, group_total
from service.publishers.zenoh_session import KeptSession, SessionKeeper, session_config

log = logging.getLogger(__name__)

TOTAL_SEGMENT = "_total"


class Aggregator(KeptSession):
    """Group totals over a Zenoh mesh; ``start()`` returns at once, ``close()`` within ~3 s."""

    def __init__(self, config: AggregateConfig, *, tick_s: float = 0.25) -> None:
        self.config = config
        self.prefix = config.zenoh.key_prefix
        self.tick_s = tick_s
        self._latest = Latest()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subscriber: Any = None
        self._queryables: dict[str, Any] = {}
        self._replies: list[Any] = []
        self._ask = threading.Event()
        self._last_sent: dict[str, tuple[tuple[object, ...], float]] = {}
        self._thread: threading.Thread | None = None
        self.received = 0
        self.rejected = 0
        self.published = 0
        zcfg = config.zenoh.session()
        self._keeper = SessionKeeper(
            lambda: session_config(zcfg),
            name="aggregator",
            on_open=self._declare,
            on_neighbours=self._ask_latest,
        )

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> Aggregator:
        self._thread = threading.Thread(target=self._run, name="aggregator-totals", daemon=True)
        self._thread.start()
        self._keeper.start()
        return self

    def close(self, timeout: float = 3.0) -> None:
        deadline = time.monotonic() + timeout
        self._stop.set()
        if self._thread is not None:
            self._thread.join(max(0.1, min(1.0, deadline - time.monotonic())))
        self._keeper.close(max(0.1, deadline - time.monotonic()))

    # -- reading ------------------------------------------------------------------------------
    def totals(self) -> dict[str, dict[str, object]]:
        """Every group's document, computed now."""
        now = time.monotonic()
        with self._lock:
            readings = dict(self._latest.readings)
        return {
            name: group_total(name, group, readings, now=now, stale_after_s=self.config.stale_after_s)
            for name, group in self.config.groups.items()
        }

    def total(self, group: str) -> dict[str, object] | None:
        if group not in self.config.groups:
            return None
        return self.totals()[group]

    # -- zenoh ----------------------------------------------------------------------------------
    def _key(self, group: str) -> str:
        return f"{self.prefix}/{TOTAL_SEGMENT}/{group}"

    def _declare(self, session: zenoh.Session) -> None:
        self._subscriber = session.declare_subscriber(
            f"{self.prefix}/*/count", zenoh.handlers.RingChannel(4096)
        )
        publishers = {}
        for group in self.config.groups:
            publishers[group] = session.declare_publisher(
                self._key(group),
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.DATA_HIGH,
            )
            self._queryables[group] = session.declare_queryable(
                self._key(group), zenoh.handlers.RingChannel(16)
            )
        self._publishers = publishers

    def _ask_latest(self) -> None:
        self._ask.set()  # the totals thread sends the query and drains its replies

    def _take(self, sample: zenoh.Sample) -> bool:
        """A count sample -> the table; True if it was a new reading."""
        key = str(sample.key_expr)
        if key.startswith(f"{self.prefix}/{TOTAL_SEGMENT}/"):
            return False  # a group named "count": our own output
        try:
            doc = json.loads(sample.payload.to_bytes())
            with self._lock:
                new = self._latest.update(doc)
        except (ValueError, TypeError) as err:
            self.rejected += 1
            log.debug("ignored a malformed count on %s: %s", key, err)
            return False
        self.received += 1
        return new

    def _drain(self, session: zenoh.Session | None) -> bool:
        """Everything zenoh has queued for us; True if a new count arrived."""
        new = False
        if self._ask.is_set() and session is not None:
            self._ask.clear()
            try:
                self._replies.append(session.get(f"{self.prefix}/*/count", timeout=2.0))
            except Exception as err:
                log.debug("asking for the latest counts failed: %s", err)
        for handler in list(self._replies):
            while True:
                try:
                    reply = handler.try_recv()
                except Exception:  # all replies in (or timed out)
                    self._replies.remove(handler)
                    break
                if reply is None:
                    break
                if reply.ok is not None:
                    new |= self._take(reply.ok)
        subscriber = self._subscriber
        while subscriber is not None:
            try:
                sample = subscriber.try_recv()
            except Exception:
                break
            if sample is None:
                break
            new |= self._take(sample)
        for group, queryable in list(self._queryables.items()):
            while True:
                try:
                    query = queryable.try_recv()
                except Exception:
                    break
                if query is None:
                    break
                try:
                    doc = self.total(group)
                    query.reply(
                        self._key(group), json.dumps(doc).encode(), encoding=zenoh.Encoding.APPLICATION_JSON
                    )
                except Exception as err:
                    log.debug("answering a query on %s failed: %s", group, err)
                finally:
                    query.drop()
        return new

    def _run(self) -> None:
        next_tick = 0.0
        while not self._stop.wait(0.02):
            if not self._publishers:
                continue
            new = self._drain(self._keeper.session)
            now = time.monotonic()
            if not new and now < next_tick:
                continue
            next_tick = now + self.tick_s
            for name, doc in self.totals().items():
                key = change_key(doc)
                sent = self._last_sent.get(name)
                if sent is not None and sent[0] == key and now - sent[1] < self.config.republish_s:
                    continue
                try:
                    self._publishers[name].put(json.dumps(doc).encode())
                except Exception as err:
                    log.debug("publishing %s failed: %s", name, err)
                    continue
                self._last_sent[name] = (key, now)
                self.published += 1
