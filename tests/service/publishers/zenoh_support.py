"""Loopback Zenoh helpers for the publisher tests: free ports, a router in a subprocess, sessions."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import pytest
import zenoh

ROUTER_SCRIPT = """
import json, sys, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"router"')
conf.insert_json5("listen/endpoints", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(conf)
print("router up", flush=True)
sys.stdin.read()  # until the test closes our stdin (or kills us)
session.close()
"""


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class RouterProcess:
    """A Zenoh router in a child process on ``tcp/127.0.0.1:port``; ``kill()`` is SIGKILL."""

    def __init__(self, port: int) -> None:
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.proc: subprocess.Popen[str] | None = None

    def start(self, timeout: float = 10.0) -> RouterProcess:
        deadline = time.monotonic() + timeout
        while True:  # the port of a router just killed can take a moment to be free again
            self.proc = subprocess.Popen(
                [sys.executable, "-c", ROUTER_SCRIPT, self.endpoint],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
            )
            assert self.proc.stdout is not None
            line = self.proc.stdout.readline()
            if line.startswith("router up"):
                return self
            self.proc.wait()
            if time.monotonic() > deadline:
                raise RuntimeError(f"router on {self.endpoint} did not start")
            time.sleep(0.2)

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(3)
            except subprocess.TimeoutExpired:
                self.kill()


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


def wait_until(predicate: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return predicate()
