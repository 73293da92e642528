"""Home Assistant MQTT device discovery: one device per camera, its sensors in one retained message.

Topic ``{prefix}/device/{node}_{camera}/config`` (``prefix`` = ``mqtt.discovery_prefix``, default
``homeassistant``; ``node`` = ``MqttConfig.node``). The payload has ``dev`` (identifiers, name,
manufacturer, model, sw_version), ``o`` (origin: this software), ``availability`` on
``{base}/status`` and ``cmps``, every component with ``p`` (its platform) and a ``unique_id``
``{node}_{camera}_{key}`` that stays the same across restarts:

- ``count``: the camera's published count (state_class ``measurement``);
- ``occupied``: a binary sensor (device_class ``occupancy``), on while the count is above 0;
- ``zone_{zone}``: each zone's people (``measurement``);
- ``line_{line}_in``, ``line_{line}_out``: each counting line's totals (``total_increasing``);
- ``phase``, ``agreement``, ``camera_state`` (diagnostic): the counting phase, the SARM/teacher
  agreement (AP50 in %, the ``counting`` object as attributes) and the source's state.

Removal (:func:`stale`): a retained config of this software for a camera no longer configured is
replaced by an empty retained payload (Home Assistant deletes the device) and its state topics are
cleared; components of a configured camera that its new config lacks (a zone or line taken out) are
sent once more as ``{"p": ...}`` alone, which removes them.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import metadata

from service.publishers.mqtt_topics import OFFLINE, ONLINE, Topics
from service.types import CameraId, CameraInfo, CameraState, CountingPhase

ORIGIN_NAME = "fisheye-occupancy"
"""``o.name`` of every discovery message this software sends (how its own retained ones are told)."""
MANUFACTURER = "fisheye occupancy"
MODEL = "Ceiling fisheye people counter"


def software_version() -> str:
    """The installed package's version (``sw_version`` of the device and the origin)."""
    try:
        return metadata.version(ORIGIN_NAME)
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class Discovery:
    """Discovery topics and payloads for one node (a daemon) under ``prefix``."""

    prefix: str
    node: str
    topics: Topics
    version: str = field(default_factory=software_version)

    @property
    def birth_topic(self) -> str:
        """Home Assistant's birth and last-will topic (``online`` when it has started)."""
        return f"{self.prefix}/status"

    @property
    def config_filter(self) -> str:
        """Every device-based discovery config on the broker (to find this node's stale ones)."""
        return f"{self.prefix}/device/+/config"

    def device_id(self, camera: CameraId) -> str:
        return f"{self.node}_{camera}"

    def config_topic(self, camera: CameraId) -> str:
        return f"{self.prefix}/device/{self.device_id(camera)}/config"

    def camera_of(self, topic: str) -> CameraId | None:
        """The camera id in a config topic of this node (``None`` for any other topic)."""
        head, tail = f"{self.prefix}/device/{self.node}_", "/config"
        if not topic.startswith(head) or not topic.endswith(tail):
            return None
        camera = topic[len(head) : -len(tail)]
        return camera if camera and "/" not in camera else None

    def components(self, info: CameraInfo) -> dict[str, dict[str, object]]:
        """The camera's components (``cmps``), keyed by a stable id."""
        uid = self.device_id(info.id)
        t = self.topics
        state = t.state(info.id)
        cmps: dict[str, dict[str, object]] = {
            "count": {
                "p": "sensor",
                "name": "People",
                "unique_id": f"{uid}_count",
                "state_topic": state,
                "value_template": "{{ value_json.count if value_json.count is not none else 'None' }}",
                "state_class": "measurement",
                "icon": "mdi:account-group",
            },
            "occupied": {
                "p": "binary_sensor",
                "name": "Occupied",
                "unique_id": f"{uid}_occupied",
                "device_class": "occupancy",
                "state_topic": state,
                "value_template": "{{ 'None' if value_json.count is none "
                "else ('ON' if value_json.count > 0 else 'OFF') }}",
            },
        }
        for zone in info.zones:
            cmps[f"zone_{zone}"] = {
                "p": "sensor",
                "name": f"Zone {zone}",
                "unique_id": f"{uid}_zone_{zone}",
                "state_topic": t.zone_count(info.id, zone),
                "state_class": "measurement",
                "icon": "mdi:account-multiple",
            }
        for line in info.lines:
            for direction in ("in", "out"):
                cmps[f"line_{line}_{direction}"] = {
                    "p": "sensor",
                    "name": f"Line {line} {direction}",
                    "unique_id": f"{uid}_line_{line}_{direction}",
                    "state_topic": t.line(info.id, line),
                    "value_template": f"{{{{ value_json['{direction}'] }}}}",  # `in` is a Jinja keyword
                    "state_class": "total_increasing",
                    "icon": "mdi:login" if direction == "in" else "mdi:logout",
                }
        cmps["phase"] = {
            "p": "sensor",
            "name": "Counting phase",
            "unique_id": f"{uid}_phase",
            "state_topic": state,
            "value_template": "{{ value_json.counting.phase if value_json.counting else 'None' }}",
            "device_class": "enum",
            "options": [p.value for p in CountingPhase],
            "entity_category": "diagnostic",
            "icon": "mdi:school",
        }
        cmps["agreement"] = {
            "p": "sensor",
            "name": "Counting agreement",
            "unique_id": f"{uid}_agreement",
            "state_topic": state,
            "value_template": "{% set c = value_json.counting %}{{ (c.agreement.ap50 * 100) | round(1) "
            "if c and c.agreement.ap50 is not none else 'None' }}",
            "json_attributes_topic": state,
            "json_attributes_template": "{{ (value_json.counting or {}) | tojson }}",
            "unit_of_measurement": "%",
            "state_class": "measurement",
            "entity_category": "diagnostic",
            "icon": "mdi:check-decagram",
        }
        cmps["camera_state"] = {
            "p": "sensor",
            "name": "Camera state",
            "unique_id": f"{uid}_camera_state",
            "state_topic": state,
            "value_template": "{{ value_json.state }}",
            "device_class": "enum",
            "options": [s.value for s in CameraState],
            "entity_category": "diagnostic",
            "icon": "mdi:cctv",
        }
        return cmps

    def config(self, info: CameraInfo, removed: Mapping[str, str] | None = None) -> dict[str, object]:
        """The camera's discovery payload; ``removed`` (component id -> platform) are sent as
        ``{"p": platform}`` alone so that Home Assistant removes them."""
        cmps: dict[str, dict[str, object]] = {key: {"p": p} for key, p in (removed or {}).items()}
        cmps.update(self.components(info))
        return {
            "dev": {
                "identifiers": [self.device_id(info.id)],
                "name": info.name or info.id,
                "manufacturer": MANUFACTURER,
                "model": MODEL,
                "sw_version": self.version,
            },
            "o": {"name": ORIGIN_NAME, "sw_version": self.version},
            "availability": [
                {
                    "topic": self.topics.status,
                    "payload_available": ONLINE.decode(),
                    "payload_not_available": OFFLINE.decode(),
                }
            ],
            "qos": 1,
            "cmps": cmps,
        }

    def stale(self, topic: str, payload: bytes, cameras: Mapping[CameraId, CameraInfo]) -> Stale | None:
        """What a retained config found on the broker leaves to clean up (None: nothing, or not ours).

        Ours: a config topic of this node whose payload names this software as its origin and whose
        state topics all lie under ``{base}/{camera}/``. For a camera not in ``cameras``: the whole
        device and every state topic it names. For a configured camera: the components its current
        config lacks (not already removed) and the state topics only they used.
        """
        camera = self.camera_of(topic)
        if camera is None or not payload:
            return None
        try:
            doc = json.loads(payload)
        except ValueError:
            return None
        if (
            not isinstance(doc, dict)
            or not isinstance(doc.get("o"), dict)
            or doc["o"].get("name") != ORIGIN_NAME
        ):
            return None
        old = doc.get("cmps")
        if not isinstance(old, dict):
            return None
        old_topics = {k: _state_topics(c) for k, c in old.items() if isinstance(c, dict)}
        own = self.topics.camera(camera) + "/"
        if not all(t.startswith(own) for ts in old_topics.values() for t in ts):
            return None
        info = cameras.get(camera)
        if info is None:
            named = {t for ts in old_topics.values() for t in ts}
            named |= {self.topics.count(camera), self.topics.state(camera)}
            return Stale(camera, device=True, clear=tuple(sorted(named)))
        new = self.components(info)
        gone = {
            key: str(c.get("p", "sensor"))
            for key, c in old.items()
            if key not in new and isinstance(c, dict) and set(c) != {"p"}
        }
        if not gone:
            return None
        kept = {t for c in new.values() for t in _state_topics(c)} | {self.topics.count(camera)}
        clear = {t for key in gone for t in old_topics.get(key, ())} - kept
        return Stale(camera, device=False, components=gone, clear=tuple(sorted(clear)))


@dataclass(frozen=True)
class Stale:
    """A retained config's leftovers: the whole ``device`` (a camera gone from the config), or its
    ``components`` (id -> platform) a zone or line took with it; ``clear``: retained state topics to
    empty."""

    camera: CameraId
    device: bool
    components: Mapping[str, str] = field(default_factory=dict)
    clear: tuple[str, ...] = ()


def _state_topics(component: Mapping[str, object]) -> set[str]:
    """The topics a component reads (``state_topic``, ``json_attributes_topic``)."""
    return {str(v) for k, v in component.items() if k in ("state_topic", "json_attributes_topic") and v}
