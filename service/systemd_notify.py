"""systemd's notify protocol (``sd_notify``) over its datagram socket, without libsystemd.

Under a unit with ``Type=notify`` and ``WatchdogSec=``, systemd sets ``NOTIFY_SOCKET`` (a path, or
``@name`` for the abstract namespace) and ``WATCHDOG_USEC``. :class:`SystemdNotifier` sends
``READY=1`` once the daemon serves, then ``WATCHDOG=1`` every half watchdog period while
``healthy()`` is true, and ``STOPPING=1`` on stop. When ``healthy()`` turns false (or the process
hangs) the pings stop and systemd kills and restarts the service (``Restart=on-failure``).
Outside systemd (no ``NOTIFY_SOCKET``) everything here does nothing.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from collections.abc import Callable

log = logging.getLogger(__name__)


def notify(message: str, *, environ: dict[str, str] | None = None) -> bool:
    """Send ``message`` (e.g. ``"READY=1"``) to systemd; False when not under systemd or on error."""
    env = os.environ if environ is None else environ
    address = env.get("NOTIFY_SOCKET", "")
    if not address or address[0] not in "/@":
        return False
    target = "\0" + address[1:] if address[0] == "@" else address
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.connect(target)
            sock.sendall(message.encode())
    except OSError as err:
        log.debug("sd_notify %r failed: %s", message, err)
        return False
    return True


def watchdog_interval(*, environ: dict[str, str] | None = None) -> float | None:
    """Seconds between pings (half of ``WATCHDOG_USEC``), or None when no watchdog is asked for."""
    env = os.environ if environ is None else environ
    usec = env.get("WATCHDOG_USEC", "")
    pid = env.get("WATCHDOG_PID", "")
    if not usec.isdigit() or int(usec) <= 0 or (pid.isdigit() and int(pid) != os.getpid()):
        return None
    return int(usec) / 2e6


class SystemdNotifier:
    """``start()`` after the daemon is up, ``stop()`` when it shuts down (both cheap no-ops outside systemd)."""

    def __init__(
        self, healthy: Callable[[], bool] = lambda: True, *, environ: dict[str, str] | None = None
    ) -> None:
        self.healthy = healthy
        self.environ = dict(os.environ if environ is None else environ)
        self.pings = 0
        self.missed = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._status: str | None = None

    def status(self, text: str) -> bool:
        """Send ``STATUS=text`` (what ``systemctl status`` shows) when it differs from the last one;
        True when sent."""
        if text == self._status:
            return False
        self._status = text
        return notify(f"STATUS={text}", environ=self.environ)

    def start(self, status: str = "serving") -> None:
        self._status = status
        notify(f"READY=1\nSTATUS={status}", environ=self.environ)
        interval = watchdog_interval(environ=self.environ)
        if interval is None or self._thread is not None:
            return
        self._thread = threading.Thread(
            target=self._run, args=(interval,), name="systemd-watchdog", daemon=True
        )
        self._thread.start()

    def _run(self, interval: float) -> None:
        while not self._stop.wait(interval):
            try:
                ok = self.healthy()
            except Exception:
                log.exception("watchdog health check failed")
                ok = False
            if ok and notify("WATCHDOG=1", environ=self.environ):
                self.pings += 1
            else:
                self.missed += 1
                log.warning("watchdog ping withheld: the daemon is not healthy")

    def stop(self) -> None:
        self._stop.set()
        notify("STOPPING=1", environ=self.environ)
        if self._thread is not None:
            self._thread.join(1.0)
            self._thread = None
