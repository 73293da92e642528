"""A Zenoh session that is opened, and kept, by a thread of its own.

``zenoh.open`` in client mode fails at once when no router answers, and peers or routers fail when
a listen endpoint is taken; the daemon must not exit for that. :class:`SessionKeeper` retries with
capped exponential backoff and jitter until it succeeds, then watches the session's neighbours
(every router, peer or client it has a transport to, polled): when one it has not seen appears (a
restarted router has a new id), it calls ``on_neighbours`` so that owners can publish their latest
state again. Once open, a zenoh session reconnects to its endpoints by itself (``connect/retry``
below); the keeper never reopens it.

Link state: the keeper also polls the session's routers and peers (``session.info.routers_zid()`` /
``peers_zid()``) and hands a :class:`~service.types.ZenohLink` to ``on_link`` whenever it changes.
With connect endpoints (``expect_link``), losing every router and peer is logged once as a warning
and its return once as info; a session that cannot open is logged once, then at debug level.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Self

import zenoh

from clients.backoff import Backoff
from service.config.model import ZENOH_LOOPBACK_LISTEN, ZenohConfig
from service.types import ZenohLink

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_MS = 1000
"""How long one client ``zenoh.open`` waits for a router before the keeper backs off and retries."""


def listen_endpoints(cfg: ZenohConfig) -> list[str]:
    """The endpoints a session of ``cfg`` listens on: ``cfg.listen``, else loopback only.

    Zenoh's own default is every interface (``tcp/[::]:0`` for a peer, ``tcp/[::]:7447`` for a
    router), with no authentication; opening the box to the network takes a listen endpoint given
    in the config or with ``--zenoh-listen``.
    """
    return list(cfg.listen) if cfg.listen else list(ZENOH_LOOPBACK_LISTEN[cfg.mode])


def session_config(cfg: ZenohConfig, *, connect_timeout_ms: int = CONNECT_TIMEOUT_MS) -> zenoh.Config:
    """``ZenohConfig`` -> ``zenoh.Config`` (mode, endpoints, scouting, TLS, reconnect behaviour).

    It starts from ``cfg.config_file`` (zenoh's JSON5 format: access control, user/password
    authentication, ...) when one is given, then sets the mode, the endpoints (listen: loopback
    only unless ``cfg.listen`` says otherwise, see :func:`listen_endpoints`), scouting and the TLS
    certificates from ``cfg``. ``connect/exit_on_failure`` is off, so peers and routers open even
    when their connect endpoints are down and keep dialling them; ``connect/retry`` makes every mode
    redial a lost endpoint every 0.25 s growing to 2 s.
    """
    conf = zenoh.Config.from_file(str(cfg.config_file)) if cfg.config_file is not None else zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    conf.insert_json5("listen/endpoints", json.dumps(listen_endpoints(cfg)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(cfg.scouting)))
    if cfg.tls is not None:
        conf.insert_json5("transport/link/tls", json.dumps(cfg.tls.link_config()))
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/timeout_ms", json.dumps(int(connect_timeout_ms)))
    conf.insert_json5(
        "connect/retry",
        json.dumps({"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2}),
    )
    return conf


class KeptSession:
    """An owner of a :class:`SessionKeeper` (the publisher, the aggregator): ``with`` starts and
    closes it, and :attr:`connected` is its keeper's."""

    _keeper: SessionKeeper

    def start(self) -> Self:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *_: object) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        """True once the session is open and has at least one router or peer."""
        return self._keeper.connected


class SessionKeeper:
    """Open a session in a thread (retrying), hand it to ``on_open``, watch neighbours, close it.

    ``on_open(session)`` declares what the owner needs; if it raises, the session is closed and the
    keeper retries. ``on_neighbours()`` is called (on the keeper's thread) each time a router or peer
    not seen before is connected, including the first one. ``on_link(link)`` is called (same thread)
    with the first link state and each time it changes; ``expect_link`` are the configured connect
    endpoints (without them an open session counts as up).
    """

    def __init__(
        self,
        make_config: Callable[[], zenoh.Config],
        *,
        name: str,
        on_open: Callable[[zenoh.Session], None],
        on_neighbours: Callable[[], None] | None = None,
        on_link: Callable[[ZenohLink], None] | None = None,
        expect_link: Sequence[str] = (),
        retry_initial_s: float = 0.5,
        retry_max_s: float = 5.0,
        poll_s: float = 0.25,
    ) -> None:
        self._make_config = make_config
        self._name = name
        self._on_open = on_open
        self._on_neighbours = on_neighbours
        self._on_link = on_link
        self._endpoints = tuple(expect_link)
        self.link = ZenohLink(endpoints=self._endpoints)
        """The latest link state (see ``on_link``)."""
        self._link_reported = False
        self._link_was_up: bool | None = None
        self._retry = (retry_initial_s, retry_max_s)
        self._poll_s = poll_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.session: zenoh.Session | None = None
        self.opened = threading.Event()
        self.open_attempts = 0
        self.open_failures = 0
        self.last_error: str | None = None
        self.neighbour_changes = 0
        self.neighbours: frozenset[str] = frozenset()

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("SessionKeeper already started")
        self._thread = threading.Thread(target=self._run, name=f"{self._name}-session", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        delays = Backoff(*self._retry, jitter=0.2)
        failures = 0
        while not self._stop.is_set():
            session = self._try_open()
            if session is not None:
                break
            delay = next(delays)
            failures += 1
            self._set_link(ZenohLink(endpoints=self._endpoints, error=self.last_error or ""))
            log.log(
                logging.WARNING if failures == 1 else logging.DEBUG,
                "%s: zenoh session not open (%s); retrying every %.1f s at most",
                self._name,
                self.last_error,
                self._retry[1],
            )
            if self._stop.wait(delay):
                return
        else:
            return
        log.info("%s: zenoh session open (zid %s)", self._name, session.zid())
        seen: set[str] = set()
        while True:
            try:
                now = {str(t.zid) for t in session.info.transports()}  # routers, peers and clients
                routers = sum(1 for _ in session.info.routers_zid())
                peers = sum(1 for _ in session.info.peers_zid())
            except Exception as err:  # a closed session: nothing more to watch
                log.debug("%s: session info failed: %s", self._name, err)
                return
            self.neighbours = frozenset(now)
            self._set_link(ZenohLink(open=True, routers=routers, peers=peers, endpoints=self._endpoints))
            if now - seen:
                seen |= now
                self.neighbour_changes += 1
                log.log(
                    logging.DEBUG if self._endpoints else logging.INFO,  # with endpoints: _set_link says it
                    "%s: connected to %s",
                    self._name,
                    ", ".join(sorted(now)),
                )
                if self._on_neighbours is not None:
                    try:
                        self._on_neighbours()
                    except Exception:
                        log.exception("%s: on_neighbours failed", self._name)
            if self._stop.wait(self._poll_s):
                return

    def _set_link(self, link: ZenohLink) -> None:
        """Record ``link``; tell ``on_link`` when it changed; log a lost or returned link once."""
        if link == self.link and self._link_reported:
            return
        self.link = link
        self._link_reported = True
        if self._endpoints and link.open and link.up != self._link_was_up:  # not open: _run logs it
            if link.up:
                log.info(
                    "%s: zenoh link up on %s (%d router(s), %d peer(s))",
                    self._name,
                    ", ".join(self._endpoints),
                    link.routers,
                    link.peers,
                )
            else:
                lost = "lost" if self._link_was_up else "down"
                log.warning("%s: zenoh link %s: %s", self._name, lost, link.problem)
            self._link_was_up = link.up
        if self._on_link is not None:
            try:
                self._on_link(link)
            except Exception:
                log.exception("%s: on_link failed", self._name)

    def _try_open(self) -> zenoh.Session | None:
        self.open_attempts += 1
        try:
            session = zenoh.open(self._make_config())
        except Exception as err:
            self.open_failures += 1
            self.last_error = str(err).split(" at /", 1)[0]
            return None
        try:
            with self._lock:
                if self._stop.is_set():
                    raise RuntimeError("closing")
                self.session = session
            self._on_open(session)
        except Exception as err:
            self.open_failures += 1
            self.last_error = f"setup failed: {err}"
            if not self._stop.is_set():
                log.exception("%s: session setup failed", self._name)
            with self._lock:
                self.session = None
            _close_quietly(session)
            return None
        self.last_error = None
        self.opened.set()
        return session

    @property
    def connected(self) -> bool:
        """True once the session is open and has at least one router or peer."""
        return self.opened.is_set() and bool(self.neighbours)

    def close(self, timeout: float = 2.0) -> None:
        """Stop retrying and close the session; returns within about ``timeout`` seconds."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        with self._lock:
            session, self.session = self.session, None
        if session is not None:
            started = time.monotonic()
            _close_quietly(session)
            log.debug("%s: session closed in %.3f s", self._name, time.monotonic() - started)


def _close_quietly(session: zenoh.Session) -> None:
    try:
        session.close()
    except Exception as err:
        log.debug("closing a zenoh session failed: %s", err)
