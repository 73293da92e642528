"""Loopback Zenoh helpers for the publisher tests: free ports, a router in a subprocess, sessions."""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import pytest
import zenoh
from children import RouterProcess, free_port
from polling import wait_until

from service.publishers.zenoh import ZenohPublisher


@pytest.fixture
def router() -> Iterator[RouterProcess]:
    proc = RouterProcess(free_port()).start()
    yield proc
    proc.stop()


def open_session(mode: str, *, connect: Sequence[str] = (), listen: Sequence[str] = ()) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/timeout_ms", "5000")
    conf.insert_json5(
        "connect/retry", '{"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}'
    )
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen) or ["tcp/127.0.0.1:0"]))
    return zenoh.open(conf)


class Collector:
    """A subscriber callback that keeps every sample and lets a test wait for a condition."""

    def __init__(self, on_sample: Callable[[zenoh.Sample], None] | None = None) -> None:
        self.samples: list[dict[str, Any]] = []
        self._cond = threading.Condition()
        self._on_sample = on_sample

    def __call__(self, sample: zenoh.Sample) -> None:
        item = {
            "key": str(sample.key_expr),
            "payload": sample.payload.to_bytes(),
            "attachment": sample.attachment.to_bytes() if sample.attachment is not None else None,
            "encoding": str(sample.encoding),
            "congestion_control": sample.congestion_control,
            "express": sample.express,
            "priority": sample.priority,
            "received": time.monotonic(),
        }
        with self._cond:
            self.samples.append(item)
            self._cond.notify_all()
        if self._on_sample is not None:
            self._on_sample(sample)

    def on(self, suffix: str) -> list[dict[str, Any]]:
        with self._cond:
            return [s for s in self.samples if s["key"].endswith(suffix)]

    def json_on(self, suffix: str) -> list[dict[str, Any]]:
        return [json.loads(s["payload"]) for s in self.on(suffix)]

    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))
        return True


def subscriber_matched(pub: ZenohPublisher, key: str, timeout: float = 10.0) -> bool:
    """True once ``pub``'s session knows a subscriber on ``key`` (a concrete key): from then on what
    ``pub`` publishes there reaches it. Asked with a probe publisher's matching status on that session."""
    probe: list[zenoh.Publisher] = []

    def matched() -> bool:
        if not probe:
            session = pub.session
            if session is None:
                return False
            probe.append(session.declare_publisher(key))
        return bool(probe[0].matching_status.matching)

    try:
        return bool(wait_until(matched, timeout, 0.01))
    finally:
        for publisher in probe:
            publisher.undeclare()


def queryable_matched(session: zenoh.Session, *keys: str, timeout: float = 10.0) -> bool:
    """True once ``session`` knows a queryable on each of ``keys`` (a querier's matching status):
    from then on a query there is answered."""
    queriers = [session.declare_querier(key) for key in keys]
    try:
        return bool(wait_until(lambda: all(q.matching_status.matching for q in queriers), timeout, 0.01))
    finally:
        for querier in queriers:
            querier.undeclare()


@contextlib.contextmanager
def subscribed(
    key: str, collector: Collector | None = None, *, mode: str = "client", connect: Sequence[str] = ()
) -> Iterator[Collector]:
    """A session of its own (``mode``, connected to ``connect``) subscribed to ``key`` with
    ``collector`` (a new one by default); undeclared and closed at the end."""
    got = collector or Collector()
    session = open_session(mode, connect=connect)
    sub = session.declare_subscriber(key, got)
    try:
        yield got
    finally:
        sub.undeclare()
        session.close()
