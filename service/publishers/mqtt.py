"""``MqttPublisher``: the daemon's counts, states and events over MQTT, with Home Assistant discovery.

Topics and payloads: :mod:`service.publishers.mqtt_topics`; discovery: :mod:`service.publishers.
mqtt_discovery`; the connection: :mod:`service.publishers.mqtt_link`; the user's reference:
docs/MQTT.md.

Threads: the hub calls this module's listeners on the pipeline's threads; they only mark the camera
as changed (a latest-per-camera mailbox: a camera's retained topics are built from its newest state
when they are sent) and put the pass's events (line crossings, completed zone visits) into a bounded
drop-oldest outbox (``mqtt.outbox``; what does not fit is dropped and counted), then return. The
link's thread (``mqtt-link``) does everything else: it connects, sends what changed after every turn
of paho's loop while fewer than ``max_in_flight`` messages wait for the broker's acknowledgement (a
slow broker makes states coalesce and events queue, never the pipeline wait), and answers the broker.

On every accepted session: ``{base}/status`` = ``online``, then every camera's retained topics at
once (from its latest pass, or before the first from the history: see
:func:`~service.publishers.mqtt_topics.restored_snapshot`), then each camera's discovery config.
Home Assistant's birth message (``{prefix}/status`` = ``online``) sends the configs again; retained
configs of cameras that left the config are removed (:meth:`Discovery.stale`). ``close()`` publishes
``offline`` before the clean disconnect; a killed daemon's broker publishes it (the last will).
Retained topics are sent again only when their payload changed (``state`` changes with every pass).
"""

from __future__ import annotations

import functools
import json
import logging
import time
from collections.abc import Mapping

import paho.mqtt.client as paho

from service.config.model import MqttConfig
from service.hub import CameraHub, Hub, Unsubscribe
from service.publishers.buffers import DropOldest, LatestMailbox
from service.publishers.mqtt_discovery import Discovery
from service.publishers.mqtt_health import report_mqtt
from service.publishers.mqtt_link import LinkState, MqttLink
from service.publishers.mqtt_topics import (
    OFFLINE,
    ONLINE,
    Message,
    Topics,
    camera_messages,
    event_messages,
    has_events,
    restored_snapshot,
)
from service.types import CameraId, CountSnapshot, HistoryReader, MqttStats

log = logging.getLogger(__name__)

MAX_IN_FLIGHT = 64
"""Messages handed to the broker and not yet acknowledged before the publisher stops handing more."""


class MqttPublisher:
    """Publish a hub's cameras over MQTT (see the module docstring).

    ``history`` (the store) gives the counts restored on start; ``line_totals`` each camera's stored
    ``{line: (in, out)}`` (the totals the pipeline starts from). ``start()`` returns at once (the
    connection is made in the background); ``close()`` within about ``close_timeout_s`` + 1 s.
    """

    def __init__(
        self,
        hub: Hub,
        config: MqttConfig,
        history: HistoryReader | None = None,
        line_totals: Mapping[CameraId, Mapping[str, tuple[int, int]]] | None = None,
        *,
        max_in_flight: int = MAX_IN_FLIGHT,
        close_timeout_s: float = 2.0,
    ) -> None:
        self.hub = hub
        self.config = config
        self.history = history
        self.max_in_flight = max_in_flight
        self.topics = Topics(config.base_topic)
        self.discovery = (
            Discovery(config.discovery_prefix, config.node, self.topics) if config.discovery else None
        )
        self._line_totals = {camera: dict(lines) for camera, lines in (line_totals or {}).items()}
        self._dirty: LatestMailbox[CameraId, bool] = LatestMailbox()
        self._events: DropOldest[Message] = DropOldest(config.outbox)
        self._resend: list[Message] = []
        """Events of a lost session the broker did not acknowledge: sent first on the next one."""
        self._resend_dropped = 0
        self._sent: dict[str, bytes] = {}
        """The payload last sent on each retained topic in this session (unchanged ones are skipped)."""
        self._restored: dict[CameraId, CountSnapshot | None] = {}
        self._removed: dict[CameraId, dict[str, str]] = {}
        """Per camera, components its retained config had and its config no longer has."""
        self._unsubscribe: list[Unsubscribe] = []
        self.births = 0
        """Home Assistant birth messages answered (discovery sent again)."""
        self.removed_devices = 0
        self.link = MqttLink(
            config,
            will=Message(self.topics.status, OFFLINE, True),
            on_connect=self._on_connect,
            on_message=self._on_message,
            on_tick=self._on_tick,
            on_lost=self._on_lost,
            on_closing=self._on_closing,
            on_link=self._on_link,
            close_timeout_s=close_timeout_s,
            max_in_flight=max_in_flight,
        )
        self._started = False

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> MqttPublisher:
        """Listen to the hub and start connecting; never blocks on the network."""
        if self._started:
            raise RuntimeError("MqttPublisher already started")
        self._started = True
        for cam in self.hub.cameras():
            camera = cam.info.id
            self._unsubscribe.append(cam.counts.subscribe(self._on_count))
            self._unsubscribe.append(cam.status.subscribe(functools.partial(self._on_change, camera)))
            self._unsubscribe.append(cam.counting.subscribe(functools.partial(self._on_change, camera)))
        self.hub.mqtt_stats = self.stats
        if self.config.tls_insecure:
            log.warning("mqtt: tls_insecure: the broker's certificate is not checked against its host name")
        report_mqtt(self.hub, self.config.broker_url, problem=f"connecting to {self.config.broker_url}")
        log.info("mqtt: publishing to %s under %s/", self.config.broker_url, self.config.base_topic)
        self.link.start()
        return self

    def close(self) -> None:
        """Stop listening, publish ``offline`` (when connected) and disconnect."""
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe.clear()
        self.link.close()

    def __enter__(self) -> MqttPublisher:
        return self if self._started else self.start()

    def __exit__(self, *_: object) -> None:
        self.close()

    def stats(self) -> MqttStats:
        """The link and the counters (``/metrics`` reads them through ``hub.mqtt_stats``)."""
        return MqttStats(
            broker=self.config.broker_url,
            connected=self.link.connected,
            connects=self.link.connects,
            published=self.link.acknowledged,
            dropped=self._events.dropped + self._resend_dropped,
            coalesced=self._dirty.replaced,
            waiting=len(self._events) + len(self._resend) + self.link.in_flight,
        )

    # -- hub listeners (the pipeline's threads: return at once) --------------------------------
    def _on_count(self, snapshot: CountSnapshot) -> None:
        if has_events(snapshot):
            for message in event_messages(self.topics, snapshot):
                self._events.put(message)
        self._dirty.put(snapshot.camera, True)

    def _on_change(self, camera: CameraId, _value: object) -> None:
        self._dirty.put(camera, True)

    # -- the link's thread ----------------------------------------------------------------------
    def _on_link(self, state: LinkState) -> None:
        report_mqtt(self.hub, self.config.broker_url, connected=state.connected, problem=state.problem)

    def _on_connect(self) -> None:
        """A new session: online, every retained topic, discovery (and listen to Home Assistant)."""
        self._sent.clear()
        if self.discovery is not None:
            self.link.subscribe([self.discovery.birth_topic, self.discovery.config_filter])
        self.link.publish(Message(self.topics.status, ONLINE, True))
        self._dirty.take_all()  # everything goes now; a pass from here on marks its camera again
        for cam in self.hub.cameras():
            self._publish_camera(cam, changed_only=False)
        self._publish_discovery()

    def _on_tick(self) -> None:
        """After each turn of the network loop: what changed, while the broker keeps up."""
        while self._resend and self.link.in_flight < self.max_in_flight:
            self.link.publish(self._resend.pop(0))
        if self.link.in_flight >= self.max_in_flight:
            return  # a slow broker: states coalesce in the mailbox, events wait in the outbox
        for camera, _ in self._dirty.take_all():
            cam = self.hub.get(camera)
            if cam is not None:
                self._publish_camera(cam, changed_only=True)
        for message in self._events.take_all():
            self.link.publish(message)

    def _on_lost(self, unacknowledged: list[Message]) -> None:
        """The session ended: its unacknowledged events go first next time (retained states are
        republished fresh on connect, never replayed)."""
        events = [m for m in unacknowledged if not m.retain] + self._resend
        keep = self.config.outbox
        self._resend_dropped += max(0, len(events) - keep)
        self._resend = events[:keep]

    def _on_closing(self) -> None:
        self.link.publish(Message(self.topics.status, OFFLINE, True))

    def _on_message(self, message: paho.MQTTMessage) -> None:
        discovery = self.discovery
        if discovery is None:
            return
        if message.topic == discovery.birth_topic:
            if message.payload == ONLINE and not message.retain:
                self.births += 1
                log.info("mqtt: Home Assistant is online: sending discovery again")
                self._publish_discovery()
            return
        if message.retain:  # a config found on the broker (ours come back live, not retained)
            self._clean_up(message.topic, bytes(message.payload))

    # -- helpers (link thread) ---------------------------------------------------------------------
    def _snapshot(self, cam: CameraHub) -> CountSnapshot | None:
        """The camera's latest pass, else (before its first) its count restored from the history."""
        latest = cam.counts.latest
        if latest is not None:
            return latest
        camera = cam.info.id
        if camera not in self._restored:
            self._restored[camera] = restored_snapshot(self.history, camera, time.time())
        return self._restored[camera]

    def _publish_camera(self, cam: CameraHub, *, changed_only: bool) -> None:
        camera = cam.info.id
        messages = camera_messages(
            self.topics,
            cam.info,
            self._snapshot(cam),
            cam.status.latest,
            cam.counting.latest,
            self._line_totals.get(camera),
        )
        for message in messages:
            if changed_only and self._sent.get(message.topic) == message.payload:
                continue
            if self.link.publish(message):
                self._sent[message.topic] = message.payload

    def _publish_discovery(self) -> None:
        discovery = self.discovery
        if discovery is None:
            return
        for cam in self.hub.cameras():
            doc = discovery.config(cam.info, self._removed.get(cam.info.id))
            self.link.publish(Message(discovery.config_topic(cam.info.id), _json(doc), True))

    def _clean_up(self, topic: str, payload: bytes) -> None:
        """Remove what a retained config of ours names and the config no longer has."""
        assert self.discovery is not None
        cameras = {cam.info.id: cam.info for cam in self.hub.cameras()}
        stale = self.discovery.stale(topic, payload, cameras)
        if stale is None:
            return
        for cleared in stale.clear:
            self.link.publish(Message(cleared, b"", True))
        if stale.device:
            self.removed_devices += 1
            log.info("mqtt: camera %s is no longer configured: removed from Home Assistant", stale.camera)
            self.link.publish(Message(topic, b"", True))
            return
        log.info(
            "mqtt: camera %s: removing %s from Home Assistant", stale.camera, ", ".join(stale.components)
        )
        self._removed.setdefault(stale.camera, {}).update(stale.components)
        info = cameras[stale.camera]
        doc = self.discovery.config(info, self._removed[stale.camera])
        self.link.publish(Message(topic, _json(doc), True))


def _json(doc: Mapping[str, object]) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()
