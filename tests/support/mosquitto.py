"""A real MQTT broker for tests: Debian's ``mosquitto`` on a loopback port, and a paho subscriber.

``Broker`` writes a small mosquitto config in a folder of the test's (``listener PORT 127.0.0.1``,
anonymous, or a password file made with ``mosquitto_passwd``, or TLS with certificates made by
``openssl``) and runs it as a child process; ``Probe`` is a real paho client that keeps every message
it receives. ``needs_mosquitto`` skips a module when the broker is not installed.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import paho.mqtt.client as paho
import pytest
from children import free_port
from paho.mqtt.enums import CallbackAPIVersion
from polling import wait_until

MOSQUITTO = shutil.which("mosquitto") or (
    "/usr/sbin/mosquitto" if os.path.exists("/usr/sbin/mosquitto") else None
)
MOSQUITTO_PASSWD = shutil.which("mosquitto_passwd")
OPENSSL = shutil.which("openssl")

needs_mosquitto = pytest.mark.skipif(
    MOSQUITTO is None, reason="Debian's mosquitto is not installed (apt-get install mosquitto; .ci/run does)"
)


@dataclass(frozen=True)
class TlsFiles:
    """A CA and a broker certificate signed by it (PEM files made by ``openssl``)."""

    ca: Path
    cert: Path
    key: Path


def make_tls_files(folder: Path, *, names: str = "IP:127.0.0.1,DNS:localhost") -> TlsFiles:
    """A fresh CA and a broker certificate for ``names`` (``subjectAltName``), signed by the CA."""
    if OPENSSL is None:
        pytest.skip("openssl is not installed")
    folder.mkdir(parents=True, exist_ok=True)
    ca, ca_key = folder / "ca.pem", folder / "ca.key"
    cert, key, csr = folder / "broker.pem", folder / "broker.key", folder / "broker.csr"
    ext = folder / "ext.cnf"
    ext.write_text(f"subjectAltName={names}\n")

    def run(*args: str) -> None:
        subprocess.run([OPENSSL, *args], check=True, capture_output=True)

    run(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-days",
        "2",
        "-subj",
        "/CN=test CA",
        "-keyout",
        str(ca_key),
        "-out",
        str(ca),
    )
    run("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=broker", "-keyout", str(key), "-out", str(csr))
    run(
        "x509",
        "-req",
        "-in",
        str(csr),
        "-CA",
        str(ca),
        "-CAkey",
        str(ca_key),
        "-CAcreateserial",
        "-days",
        "2",
        "-extfile",
        str(ext),
        "-out",
        str(cert),
    )
    return TlsFiles(ca, cert, key)


class Broker:
    """``mosquitto -c CONFIG`` on ``127.0.0.1:port``; ``stop()`` is SIGTERM, ``kill()`` SIGKILL.

    ``users`` ({name: password}) turns anonymous access off and writes a password file with
    ``mosquitto_passwd``; ``tls`` makes the listener TLS-only. Retained messages live as long as the
    process (no persistence): a restarted broker starts empty.
    """

    def __init__(
        self,
        folder: Path,
        *,
        port: int | None = None,
        users: dict[str, str] | None = None,
        tls: TlsFiles | None = None,
    ) -> None:
        if MOSQUITTO is None:
            pytest.skip("mosquitto is not installed")
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self.port = port or free_port()
        self.host = "127.0.0.1"
        self.log = folder / "mosquitto.log"
        lines = [
            f"listener {self.port} 127.0.0.1",
            "persistence false",
            f"log_dest file {self.log}",
            "log_type all",
        ]
        if os.geteuid() == 0:
            lines.append("user root")  # as root mosquitto would switch to its own user: tmp_path is 0700
        if users:
            if MOSQUITTO_PASSWD is None:
                pytest.skip("mosquitto_passwd is not installed")
            passwd = folder / "passwd"
            for i, (user, password) in enumerate(users.items()):
                flags = ["-b", "-c"] if i == 0 else ["-b"]
                subprocess.run([MOSQUITTO_PASSWD, *flags, str(passwd), user, password], check=True)
            lines += ["allow_anonymous false", f"password_file {passwd}"]
        else:
            lines.append("allow_anonymous true")
        if tls is not None:
            lines += [f"cafile {tls.ca}", f"certfile {tls.cert}", f"keyfile {tls.key}"]
        self.config = folder / "mosquitto.conf"
        self.config.write_text("\n".join(lines) + "\n")
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = 15.0) -> Broker:
        assert MOSQUITTO is not None
        self.proc = subprocess.Popen(
            [MOSQUITTO, "-c", str(self.config)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        if not wait_until(self.listening, timeout):
            raise RuntimeError("mosquitto did not listen")
        return self

    def listening(self) -> bool:
        """Whether the started broker accepts a connection now; RuntimeError once it has exited."""
        assert self.proc is not None
        if self.proc.poll() is not None:
            err = self.proc.stderr.read().decode() if self.proc.stderr else ""
            raise RuntimeError(f"mosquitto exited: {err} {self.log_text()[-2000:]}")
        try:
            with socket.create_connection((self.host, self.port), timeout=0.5):
                return True
        except OSError:
            return False

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        if self.running:
            assert self.proc is not None
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.kill()

    def kill(self) -> None:
        if self.running:
            assert self.proc is not None
            self.proc.kill()
            self.proc.wait(5)


@dataclass(frozen=True)
class Received:
    topic: str
    payload: bytes
    retain: bool
    qos: int

    def json(self) -> Any:
        return json.loads(self.payload)


class Probe:
    """A real paho subscriber on ``topics`` (default everything) that keeps every message."""

    def __init__(
        self,
        broker: Broker,
        topics: tuple[str, ...] = ("#",),
        *,
        username: str | None = None,
        password: str | None = None,
        tls: TlsFiles | None = None,
    ) -> None:
        self.messages: list[Received] = []
        self._cond = threading.Condition()
        self._subscribed = threading.Event()
        self.client = paho.Client(CallbackAPIVersion.VERSION2, client_id=f"probe-{id(self)}")
        if username is not None:
            self.client.username_pw_set(username, password)
        if tls is not None:
            self.client.tls_set(ca_certs=str(tls.ca))
        self.topics = topics
        self.client.on_connect = self._on_connect
        self.client.on_message = self._on_message
        self.client.on_subscribe = lambda *_: self._subscribed.set()
        self.broker = broker

    def __enter__(self) -> Probe:
        self.client.connect(self.broker.host, self.broker.port, keepalive=30)
        self.client.loop_start()
        assert self._subscribed.wait(10), "the probe did not subscribe"
        return self

    def __exit__(self, *_: object) -> None:
        self.client.disconnect()
        self.client.loop_stop()

    def _on_connect(self, client: paho.Client, *_: Any) -> None:
        client.subscribe([(t, 1) for t in self.topics])

    def _on_message(self, _client: paho.Client, _userdata: Any, message: paho.MQTTMessage) -> None:
        item = Received(message.topic, bytes(message.payload), bool(message.retain), message.qos)
        with self._cond:
            self.messages.append(item)
            self._cond.notify_all()

    def publish(self, topic: str, payload: bytes | str, *, retain: bool = False) -> None:
        self.client.publish(topic, payload, qos=1, retain=retain).wait_for_publish(10)

    def on(self, topic: str) -> list[Received]:
        with self._cond:
            return [m for m in self.messages if m.topic == topic]

    def last(self, topic: str) -> Received | None:
        found = self.on(topic)
        return found[-1] if found else None

    def mark(self) -> int:
        """The number of messages so far (``after=`` of :meth:`wait_for`)."""
        with self._cond:
            return len(self.messages)

    def wait_for(
        self, predicate: Callable[[Received], bool], timeout: float = 30.0, *, after: int = 0
    ) -> Received | None:
        """The first message from position ``after`` on that satisfies ``predicate``, waiting up to
        ``timeout`` seconds for it."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for item in self.messages[after:]:
                    if predicate(item):
                        return item
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))

    def wait_topic(
        self, topic: str, payload: bytes | None = None, timeout: float = 30.0, *, after: int = 0
    ) -> Received | None:
        return self.wait_for(
            lambda m: m.topic == topic and (payload is None or m.payload == payload), timeout, after=after
        )


def retained(
    broker: Broker,
    topics: tuple[str, ...],
    expect: Callable[[dict[str, Received]], bool],
    timeout: float = 20.0,
    **login: Any,
) -> dict[str, Received]:
    """What a client that subscribes now gets as retained on ``topics``: ``{topic: message}``. A fresh
    subscriber is asked again (every few tenths of a second) until ``expect`` holds of its retained
    messages or ``timeout`` passed; the last answer is returned. ``login``: :class:`Probe`'s
    ``username``, ``password``, ``tls``."""
    answers: list[dict[str, Received]] = []

    def expected() -> bool:
        answers.append(retained_now(broker, topics, **login))
        return expect(answers[-1])

    wait_until(expected, timeout, 0.2)
    return answers[-1]


def retained_now(broker: Broker, topics: tuple[str, ...], **login: Any) -> dict[str, Received]:
    """The retained messages a client that subscribes to ``topics`` now gets: ``{topic: message}``.

    The broker sends them on the subscription, before anything published after it: once a message
    the probe sends itself after subscribing comes back, every retained message is in."""
    sentinel = f"probe-end/{uuid.uuid4().hex}"
    with Probe(broker, (*topics, sentinel), **login) as probe:
        probe.publish(sentinel, b"end")
        assert probe.wait_topic(sentinel, timeout=10), "the broker never sent the probe its own message"
        return {m.topic: m for m in probe.messages if m.retain}
