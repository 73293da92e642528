"""The MQTT connection: a paho-mqtt 2.x client (callback API v2) kept by a thread of its own.

:class:`MqttLink` connects to ``mqtt.host:port`` (TLS and the user/password of the config), with the
last will ``{base}/status`` = ``offline`` (retained), and runs paho's network loop on its thread.
Every callback of its owner (``on_connect``, ``on_message``, ``on_tick``, ``on_closing``, ``on_link``)
runs on that thread, and so does every :meth:`MqttLink.publish`: no lock around the client.

Reconnects use the project's :class:`clients.backoff.Backoff` (``mqtt.reconnect_min_s`` doubling to
``reconnect_max_s``, jitter; reset once a session was accepted). The password file is read again at
each try (a secret mounted later, a rotated password); the password is never kept on this object,
logged or put in an error. A lost session's unacknowledged messages are taken back from paho and
handed to ``on_lost`` (the owner resends its events and republishes its states fresh), so a stale
retained value is never replayed over a newer one.

On :meth:`close` the thread calls ``on_closing`` (the owner publishes ``offline``), waits up to
``close_timeout_s`` for the broker to acknowledge what is in flight, then disconnects cleanly (the
broker then drops the last will).
"""

from __future__ import annotations

import logging
import ssl
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import paho.mqtt.client as paho
from paho.mqtt.enums import CallbackAPIVersion, MQTTErrorCode

from clients.backoff import Backoff
from service.config.model import MqttConfig
from service.publishers.mqtt_topics import QOS, Message

log = logging.getLogger(__name__)
paho_log = logging.getLogger(f"{__name__}.paho")

LOOP_S = 0.05
"""How long one turn of paho's network loop waits for the socket (the owner's tick follows each turn)."""
CONNECT_TIMEOUT_S = 3.0
"""TCP (and TLS handshake) timeout of one connection attempt."""
CONNACK_TIMEOUT_S = 10.0
"""A broker that accepted TCP but has not answered the MQTT CONNECT within this long is given up on."""


@dataclass(frozen=True, slots=True)
class LinkState:
    """The connection as health shows it: ``problem`` is one line while not connected."""

    connected: bool = False
    problem: str | None = None


class PasswordError(Exception):
    """The password file cannot be read (the message names the file, never its content)."""


class TlsFilesError(Exception):
    """The CA or client certificate files cannot be loaded."""


def read_password(path: Path) -> str:
    """The first line of ``path`` without its line ending; ``PasswordError`` naming the file."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else type(err).__name__
        raise PasswordError(f"cannot read mqtt.password_file {path}: {reason}") from None
    lines = text.splitlines()
    return lines[0] if lines else ""


def tls_context(config: MqttConfig) -> ssl.SSLContext:
    """The TLS context of ``config``: the broker's certificate checked against ``tls_ca_certs`` (else
    the system's CAs) and, unless ``tls_insecure``, against the host name; the client certificate."""
    cafile = str(config.tls_ca_certs) if config.tls_ca_certs is not None else None
    context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=cafile)
    if config.tls_client_cert is not None and config.tls_client_key is not None:
        context.load_cert_chain(str(config.tls_client_cert), str(config.tls_client_key))
    if config.tls_insecure:
        context.check_hostname = False  # the chain is still verified (verify_mode stays CERT_REQUIRED)
    return context


def describe(err: BaseException) -> str:
    """One line for a failed connection attempt (``connection refused``, ``TLS: certificate verify
    failed: ...``)."""
    if isinstance(err, ssl.SSLCertVerificationError):
        return f"TLS: certificate verify failed: {err.verify_message or err.reason or err}"
    if isinstance(err, ssl.SSLError):
        return f"TLS: {err.reason or err}"
    if isinstance(err, ConnectionRefusedError):
        return "connection refused"
    if isinstance(err, TimeoutError):
        return "no answer (timed out)"
    if isinstance(err, OSError) and err.strerror:
        return err.strerror[:1].lower() + err.strerror[1:]
    return str(err) or type(err).__name__


class MqttLink:
    """Keep one MQTT connection to the broker of ``config`` (see the module docstring).

    ``on_connect()`` runs when the broker accepted a session; ``on_message(message)`` for every
    message of a subscription; ``on_tick()`` after every turn of the network loop while connected;
    ``on_lost(messages)`` with the unacknowledged messages of a session that ended; ``on_closing()``
    once, connected, before the clean disconnect; ``on_link(state)`` when the link state changes.
    ``max_in_flight``: paho's window of messages sent and not yet acknowledged.
    """

    def __init__(
        self,
        config: MqttConfig,
        *,
        will: Message,
        on_connect: Callable[[], None],
        on_message: Callable[[paho.MQTTMessage], None],
        on_tick: Callable[[], None],
        on_lost: Callable[[list[Message]], None],
        on_closing: Callable[[], None],
        on_link: Callable[[LinkState], None],
        close_timeout_s: float = 2.0,
        max_in_flight: int = 64,
    ) -> None:
        self.config = config
        self.max_in_flight = max_in_flight
        self._will = will
        self._on_connect, self._on_message, self._on_tick = on_connect, on_message, on_tick
        self._on_lost, self._on_closing, self._on_link = on_lost, on_closing, on_link
        self.close_timeout_s = close_timeout_s
        self._client: paho.Client | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._connected = False
        self._refused: str | None = None
        self._was_accepted = False
        self._pending: set[int] = set()
        self.state = LinkState()
        self.attempts = 0
        self.connects = 0
        self.acknowledged = 0
        self.publish_errors = 0
        self._last_problem: str | None = None

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("MqttLink already started")
        self._thread = threading.Thread(target=self._run, name="mqtt-link", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Say goodbye (``on_closing``, acknowledged or ``close_timeout_s``) and disconnect; returns
        within about ``close_timeout_s`` + 1 s even when the thread is stuck in a connection attempt."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(self.close_timeout_s + 1.0)

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def in_flight(self) -> int:
        """Messages handed to the broker and not acknowledged yet."""
        return len(self._pending)

    def publish(self, message: Message) -> bool:
        """Send ``message`` at QoS 1 (link thread only, while connected); False when paho refused it."""
        client = self._client
        if client is None:
            return False
        try:
            info = client.publish(message.topic, message.payload, qos=QOS, retain=message.retain)
        except (ValueError, TypeError) as err:
            self.publish_errors += 1
            log.warning("mqtt: cannot publish on %s: %s", message.topic, err)
            return False
        if info.rc not in (MQTTErrorCode.MQTT_ERR_SUCCESS, MQTTErrorCode.MQTT_ERR_NO_CONN):
            self.publish_errors += 1
            log.debug("mqtt: publish on %s refused: %s", message.topic, paho.error_string(info.rc))
            return False
        self._pending.add(info.mid)
        return True

    def subscribe(self, topics: list[str]) -> None:
        """Subscribe to ``topics`` at QoS 1 (link thread only, while connected)."""
        if self._client is not None and topics:
            self._client.subscribe([(t, QOS) for t in topics])

    # -- the thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        cfg = self.config
        delays = Backoff(cfg.reconnect_min_s, cfg.reconnect_max_s, jitter=0.2)
        while not self._stop.is_set():
            problem = self._session()
            if self._stop.is_set():
                break
            if self.connects and self._was_accepted:
                delays.reset()
            delay = next(delays)
            self._report(
                LinkState(False, f"{problem} ({cfg.broker_url}; retrying within {delay:.1f} s)"), problem
            )
            if self._stop.wait(delay):
                break
        self._shutdown_client()

    def _session(self) -> str:
        """One connection: connect, run the loop until it ends; the reason it ended (or "stopping")."""
        self.attempts += 1
        self._was_accepted = False
        self._refused = None
        cfg = self.config
        try:
            client = self._client or self._new_client()
            if cfg.username is not None:
                password = read_password(cfg.password_file) if cfg.password_file is not None else None
                client.username_pw_set(cfg.username, password)
            rc = client.connect(cfg.host, cfg.broker_port, keepalive=cfg.keepalive_s)
        except (PasswordError, TlsFilesError) as err:
            return str(err)
        except (OSError, ValueError) as err:
            return describe(err)
        if rc != MQTTErrorCode.MQTT_ERR_SUCCESS:
            return paho.error_string(rc)
        deadline = time.monotonic() + CONNACK_TIMEOUT_S
        problem = "stopping"
        while True:
            rc = client.loop(timeout=LOOP_S)
            if self._stop.is_set():
                if self._connected:
                    self._goodbye(client)
                break
            if rc != MQTTErrorCode.MQTT_ERR_SUCCESS:
                problem = self._refused or self._lost_reason(rc)
                break
            if self._connected:
                try:
                    self._on_tick()
                except Exception:
                    log.exception("mqtt: sending failed (contained)")
            elif time.monotonic() > deadline:
                problem = f"no answer to CONNECT within {CONNACK_TIMEOUT_S:.0f} s"
                break
        self._end_session(client)
        return problem

    def _lost_reason(self, rc: MQTTErrorCode) -> str:
        if rc == MQTTErrorCode.MQTT_ERR_CONN_LOST or rc == MQTTErrorCode.MQTT_ERR_NO_CONN:
            return "connection lost" if self._was_accepted else "the broker closed the connection"
        return paho.error_string(rc)

    def _new_client(self) -> paho.Client:
        cfg = self.config
        client = paho.Client(
            CallbackAPIVersion.VERSION2,
            client_id=cfg.client,
            clean_session=True,
            protocol=paho.MQTTv311,
            reconnect_on_failure=False,
        )
        client.on_log = _paho_log  # paho's own lines at debug level: this module reports the problems
        client.connect_timeout = CONNECT_TIMEOUT_S
        client.max_inflight_messages_set(self.max_in_flight)
        client.will_set(self._will.topic, self._will.payload, qos=QOS, retain=self._will.retain)
        if cfg.uses_tls:
            try:
                context = tls_context(cfg)
            except (OSError, ValueError) as err:
                raise TlsFilesError(
                    f"cannot load the TLS files (mqtt.tls_ca_certs, tls_client_cert, "
                    f"tls_client_key): {describe(err)}"
                ) from None
            client.tls_set_context(context)
        client.on_connect = self._handle_connect
        client.on_disconnect = self._handle_disconnect
        client.on_publish = self._handle_publish
        client.on_message = self._handle_message
        self._client = client
        return client

    def _goodbye(self, client: paho.Client) -> None:
        """Connected and closing: ``on_closing`` (publishes ``offline``), wait for the broker's
        acknowledgements up to ``close_timeout_s``, disconnect cleanly."""
        try:
            self._on_closing()
        except Exception:
            log.exception("mqtt: on_closing failed (contained)")
        deadline = time.monotonic() + self.close_timeout_s
        while self._pending and time.monotonic() < deadline:
            if client.loop(timeout=LOOP_S) != MQTTErrorCode.MQTT_ERR_SUCCESS:
                return
        client.disconnect()
        end = time.monotonic() + 0.5
        while self._connected and time.monotonic() < end:
            if client.loop(timeout=LOOP_S) != MQTTErrorCode.MQTT_ERR_SUCCESS:
                break

    def _end_session(self, client: paho.Client) -> None:
        """The session is over: take its unacknowledged messages back from paho for the owner."""
        self._connected = False
        self._pending.clear()
        lost = [Message(m.topic, bytes(m.payload), bool(m.retain)) for m in client.drop_out_messages()]
        try:
            self._on_lost(lost)
        except Exception:
            log.exception("mqtt: on_lost failed (contained)")

    def _shutdown_client(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            try:
                if client.socket() is not None:
                    client.disconnect()
                    client.loop(timeout=LOOP_S)  # sends the DISCONNECT and closes the socket
            except Exception as err:
                log.debug("mqtt: closing the client failed: %s", err)
        self._report(LinkState(False, None), None)

    # -- paho callbacks (this thread, inside client.loop) --------------------------------------
    def _handle_connect(self, _c: paho.Client, _u: Any, _flags: Any, reason: Any, _props: Any) -> None:
        if reason.is_failure:
            hint = " (check mqtt.username and mqtt.password_file)" if reason.value in (0x86, 0x87) else ""
            self._refused = f"the broker refused the connection: {reason}{hint}"
            return
        self._connected = True
        self._was_accepted = True
        self.connects += 1
        self._report(LinkState(True, None), None)
        try:
            self._on_connect()
        except Exception:
            log.exception("mqtt: on_connect failed (contained)")

    def _handle_disconnect(self, _c: paho.Client, _u: Any, _flags: Any, reason: Any, _props: Any) -> None:
        self._connected = False

    def _handle_publish(self, _c: paho.Client, _u: Any, mid: int, _reason: Any, _props: Any) -> None:
        if mid in self._pending:
            self._pending.discard(mid)
            self.acknowledged += 1

    def _handle_message(self, _c: paho.Client, _u: Any, message: paho.MQTTMessage) -> None:
        try:
            self._on_message(message)
        except Exception:
            log.exception("mqtt: handling a message on %s failed (contained)", message.topic)

    # -- link state -----------------------------------------------------------------------------
    def _report(self, state: LinkState, problem: str | None) -> None:
        """Record ``state``; tell ``on_link`` when it changed; log a new problem once (a refused login
        as an error, others as warnings; the same problem again at debug level)."""
        url = self.config.broker_url
        if state.connected:
            log.info("mqtt: connected to %s as %s", url, self.config.client)
        elif problem is not None:
            level = logging.DEBUG if problem == self._last_problem else logging.WARNING
            if problem != self._last_problem and problem.startswith("the broker refused"):
                level = logging.ERROR
            log.log(level, "mqtt: not connected to %s: %s", url, problem)
        self._last_problem = problem if not state.connected else None
        if state != self.state:
            self.state = state
            try:
                self._on_link(state)
            except Exception:
                log.exception("mqtt: on_link failed (contained)")


def _paho_log(_client: paho.Client, _userdata: Any, _level: int, line: str) -> None:
    paho_log.debug("%s", line)
