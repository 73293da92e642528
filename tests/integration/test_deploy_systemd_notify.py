"""service.systemd_notify against a real AF_UNIX datagram socket, as systemd's NOTIFY_SOCKET."""

from __future__ import annotations

import contextlib
import os
import socket
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

from polling import wait_until

from service.systemd_notify import SystemdNotifier, notify, watchdog_interval


def receiver(path: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(2.0)
    return sock


def test_notify_paths_abstract_and_absent(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    with receiver(path) as sock:
        assert notify("READY=1", environ={"NOTIFY_SOCKET": path})
        assert sock.recv(256) == b"READY=1"
    name = f"occupancy-test-{os.getpid()}"
    with receiver("\0" + name) as sock:
        assert notify("STATUS=x", environ={"NOTIFY_SOCKET": "@" + name})
        assert sock.recv(256) == b"STATUS=x"
    assert not notify("READY=1", environ={})
    assert not notify("READY=1", environ={"NOTIFY_SOCKET": str(tmp_path / "nobody")})


def test_watchdog_interval_is_half_the_period_and_only_for_this_pid() -> None:
    assert watchdog_interval(environ={"WATCHDOG_USEC": "60000000"}) == 30.0
    assert watchdog_interval(environ={"WATCHDOG_USEC": "60000000", "WATCHDOG_PID": str(os.getpid())}) == 30.0
    assert watchdog_interval(environ={"WATCHDOG_USEC": "60000000", "WATCHDOG_PID": "1"}) is None
    assert watchdog_interval(environ={}) is None


def test_pings_while_healthy_withheld_when_not(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    healthy = [True]
    with receiver(path) as sock:
        notifier = SystemdNotifier(
            lambda: healthy[0], environ={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"}
        )
        notifier.start()
        assert sock.recv(256).startswith(b"READY=1")
        assert sock.recv(256) == b"WATCHDOG=1"
        healthy[0] = False
        assert wait_until(lambda: notifier.missed >= 1, 10), "the notifier never saw the daemon unhealthy"
        sock.setblocking(False)  # a ping is sent before the next check: all of them are here now
        with contextlib.suppress(BlockingIOError):
            while True:  # drain pings sent before the flip
                sock.recv(256)
        missed = notifier.missed
        assert wait_until(lambda: notifier.missed >= missed + 2, 10), "the notifier stopped checking"
        with pytest.raises(BlockingIOError):
            sock.recv(256)  # no ping while unhealthy
        notifier.stop()
        sock.settimeout(2.0)
        assert sock.recv(256) == b"STOPPING=1"
        assert notifier.pings >= 1
