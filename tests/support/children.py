"""Child processes for tests: ``Child`` (prints one line once ready), a Zenoh ``RouterProcess``, and
``free_port``."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile

from polling import wait_until

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def zenoh_script(mode: str, endpoints: str, *, setup: str = "", wait: str = "sys.stdin.read()") -> str:
    """A ``python -c`` script: a Zenoh ``mode`` session with ``endpoints`` (``listen/endpoints`` or
    ``connect/endpoints``) ``[argv[1]]``, then ``setup``; prints ``up``, then ``wait`` (by default
    until the test closes its stdin or kills it)."""
    return f"""
import json, sys, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"{mode}"')
conf.insert_json5("{endpoints}", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(conf)
{setup}
print("up", flush=True)
{wait}
session.close()
"""


ROUTER_SCRIPT = zenoh_script("router", "listen/endpoints")
"""A Zenoh router listening on ``argv[1]``; prints ``up`` once it does."""


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class Child:
    """A child process (run in the repository) that prints one line once ready; ``kill()`` is SIGKILL.

    ``stop()`` sends SIGTERM (SIGKILL after 5 s). Its stderr is kept for :meth:`stderr_tail`.
    """

    def __init__(self, args: list[str]) -> None:
        self.args = args
        self.proc: subprocess.Popen[str] | None = None
        self.first_line = ""
        self.stderr = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 - lives as long as the child; read on failure

    def stderr_tail(self, lines: int = 15) -> str:
        self.stderr.seek(0)
        return "".join(self.stderr.readlines()[-lines:])

    def start(self, timeout: float = 15.0) -> Child:
        """Start it, again while it exits before its first line (for up to ``timeout`` s)."""
        if not wait_until(self._start_once, timeout, 0.2):
            raise RuntimeError(f"{self.args} did not start")
        return self

    def _start_once(self) -> bool:
        """Start the process; whether it printed its first line (else it has exited)."""
        self.proc = subprocess.Popen(
            self.args,
            cwd=REPO,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self.stderr,
            text=True,
        )
        assert self.proc.stdout is not None
        self.first_line = self.proc.stdout.readline()
        if self.first_line:
            return True
        self.proc.wait()  # e.g. a router whose port is not free again yet
        return False

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.kill()


class RouterProcess(Child):
    """A Zenoh router in a child process on ``tcp/127.0.0.1:port``; ``kill()`` is SIGKILL."""

    def __init__(self, port: int) -> None:
        self.endpoint = f"tcp/127.0.0.1:{port}"
        super().__init__([sys.executable, "-c", ROUTER_SCRIPT, self.endpoint])

    def start(self, timeout: float = 10.0) -> RouterProcess:
        super().start(timeout)
        return self

    def stop(self) -> None:
        """Close its stdin: the router closes its session and exits (SIGKILL after 3 s)."""
        if self.proc is not None and self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(3)
            except subprocess.TimeoutExpired:
                self.kill()
