"""MqttPublisher against a real broker (Debian's mosquitto on a loopback port), the real hub and a real
paho subscriber: retained topics, updates, events, Home Assistant discovery, birth, removal, offline."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from mosquitto import Broker, Probe, needs_mosquitto, retained
from polling import wait_until

from service.config.model import MqttConfig
from service.hub import Hub
from service.publishers.mqtt import MqttPublisher
from service.store.history import HistoryStore
from service.types import (
    Agreement,
    CameraInfo,
    CameraState,
    CameraStatus,
    CountingPhase,
    CountingStatus,
    CountSnapshot,
    LineFigure,
    ZoneFigure,
)

pytestmark = [needs_mosquitto, pytest.mark.timeout(120)]

T0 = 1_767_268_800.0  # 2026-01-01T12:00:00Z
COUNTING = CountingStatus(
    "teacher", CountingPhase.LEARNING, Agreement(0.5, 1.25, 12), since=T0, reason="learning"
)


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    proc = Broker(tmp_path / "broker").start()
    yield proc
    proc.stop()


def lobby(
    zones: tuple[str, ...] = ("desk",), lines: tuple[str, ...] = ("door",), camera: str = "cam0"
) -> CameraInfo:
    return CameraInfo(id=camera, name="Lobby", source="file:x.mp4", zones=zones, lines=lines)


def config(broker: Broker, **kw: object) -> MqttConfig:
    return MqttConfig(
        enabled=True, host=broker.host, port=broker.port, reconnect_min_s=0.2, reconnect_max_s=1.0, **kw
    )  # type: ignore[arg-type]


def snap(
    count: int,
    smoothed: float,
    ts: float,
    *,
    zones: tuple[ZoneFigure, ...] = (),
    lines: tuple[LineFigure, ...] = (),
    camera: str = "cam0",
) -> CountSnapshot:
    return CountSnapshot(camera, count, smoothed, ts, frame=int(ts - T0), zones=zones, lines=lines)


def streaming(hub: Hub, camera: str = "cam0") -> None:
    cam = hub.get(camera)
    assert cam is not None
    cam.status.publish(CameraStatus(camera, CameraState.STREAMING, T0))
    cam.counting.publish(COUNTING)


def test_retained_topics_after_start_updates_and_events(broker: Broker) -> None:
    hub = Hub([lobby()])
    streaming(hub)
    cam = hub.get("cam0")
    assert cam is not None
    first = snap(3, 2.5, T0 + 1, zones=(ZoneFigure("desk", 2, 1.0, 2.0),), lines=(LineFigure("door", 4, 1),))
    cam.counts.publish(first)
    pub = MqttPublisher(hub, config(broker)).start()
    try:
        want = {
            "occupancy/status",
            "occupancy/cam0/count",
            "occupancy/cam0/state",
            "occupancy/cam0/zones/desk/count",
            "occupancy/cam0/lines/door",
        }
        found = retained(broker, ("occupancy/#",), lambda got: want <= set(got))
        assert want <= set(found), found.keys()
        assert found["occupancy/status"].payload == b"online"
        assert found["occupancy/cam0/count"].payload == b"3"  # the published count: 2.5 rounded half up
        assert found["occupancy/cam0/zones/desk/count"].payload == b"2"
        assert found["occupancy/cam0/lines/door"].json() == {"in": 4, "out": 1}
        state = found["occupancy/cam0/state"].json()
        assert state == {
            "v": 1,
            "camera": "cam0",
            "count": 3,
            "raw": 3,
            "timestamp": "2026-01-01T12:00:01.000Z",
            "state": "streaming",
            "counting": COUNTING.to_json(),
        }
        assert all(m.qos == 1 for m in found.values())

        with Probe(broker, ("occupancy/#",)) as probe:
            mark = probe.mark()
            crossing = LineFigure("door", 5, 1, crossings=((7, "in"),), crossed_at=(T0 + 1.5,))
            visit = ZoneFigure("desk", 1, 0.0, 0.0, visits=((9, T0 - 4.0, T0 + 2.0),))
            cam.counts.publish(snap(5, 5.0, T0 + 2, zones=(visit,), lines=(crossing,)))
            assert probe.wait_topic("occupancy/cam0/count", b"5", after=mark)
            event = probe.wait_topic("occupancy/cam0/lines/door/crossing", after=mark)
            assert event is not None and not event.retain and event.qos == 1
            assert event.json() == {
                "v": 1,
                "camera": "cam0",
                "line": "door",
                "track_id": 7,
                "direction": "in",
                "timestamp": "2026-01-01T12:00:01.500Z",
            }
            ended = probe.wait_topic("occupancy/cam0/zones/desk/visit", after=mark)
            assert ended is not None and not ended.retain
            assert ended.json() == {
                "v": 1,
                "camera": "cam0",
                "zone": "desk",
                "track_id": 9,
                "entered_at": "2026-01-01T11:59:56.000Z",
                "left_at": "2026-01-01T12:00:02.000Z",
                "dwell_s": 6.0,
            }
            assert probe.wait_for(
                lambda m: m.topic.endswith("/lines/door") and m.json()["in"] == 5, after=mark
            )
            assert probe.wait_topic("occupancy/cam0/zones/desk/count", b"1", after=mark)
            # the camera's state changes: the state document follows, unchanged topics are not sent again
            mark = probe.mark()
            cam.status.publish(CameraStatus("cam0", CameraState.RECONNECTING, T0 + 3))
            changed = probe.wait_for(lambda m: m.topic == "occupancy/cam0/state", after=mark)
            assert changed is not None and changed.json()["state"] == "reconnecting"
            assert changed.json()["count"] == 5
            assert probe.on("occupancy/cam0/count")[-1].payload == b"5"
            assert len([m for m in probe.messages[mark:] if m.topic == "occupancy/cam0/count"]) == 0
    finally:
        pub.close()
    stats = pub.stats()
    assert stats.connects == 1 and stats.dropped == 0 and stats.published >= 10


def test_offline_is_published_on_close(broker: Broker) -> None:
    hub = Hub([lobby()])
    with Probe(broker, ("occupancy/status",)) as probe:
        pub = MqttPublisher(hub, config(broker)).start()
        assert probe.wait_topic("occupancy/status", b"online")
        mark = probe.mark()
        pub.close()
        assert probe.wait_topic("occupancy/status", b"offline", after=mark)
    found = retained(broker, ("occupancy/status",), lambda got: bool(got))
    assert found["occupancy/status"].payload == b"offline"
    assert "mqtt" not in hub.degraded


def discovery_of(broker: Broker, camera: str = "cam0") -> dict[str, object]:
    topic = f"homeassistant/device/occupancy_{camera}/config"
    found = retained(broker, (topic,), lambda got: topic in got)
    assert topic in found, f"no retained discovery config on {topic}"
    doc = json.loads(found[topic].payload)
    assert isinstance(doc, dict)
    return doc


def test_discovery_payload_has_device_origin_availability_and_components(broker: Broker) -> None:
    hub = Hub([lobby(zones=("desk", "sofa"), lines=("door",))])
    streaming(hub)
    with MqttPublisher(hub, config(broker)).start() as pub:
        doc = discovery_of(broker)
    assert pub.stats().connects == 1
    assert doc["dev"] == {
        "identifiers": ["occupancy_cam0"],
        "name": "Lobby",
        "manufacturer": "fisheye occupancy",
        "model": "Ceiling fisheye people counter",
        "sw_version": doc["o"]["sw_version"],
    }  # type: ignore[index]
    assert doc["o"]["name"] == "fisheye-occupancy"  # type: ignore[index]
    assert doc["availability"] == [
        {"topic": "occupancy/status", "payload_available": "online", "payload_not_available": "offline"}
    ]
    cmps = doc["cmps"]
    assert isinstance(cmps, dict)
    assert all("p" in c and "unique_id" in c for c in cmps.values())
    ids = [c["unique_id"] for c in cmps.values()]
    assert len(set(ids)) == len(ids) and all(i.startswith("occupancy_cam0_") for i in ids)
    assert set(cmps) == {
        "count",
        "occupied",
        "zone_desk",
        "zone_sofa",
        "line_door_in",
        "line_door_out",
        "phase",
        "agreement",
        "camera_state",
    }
    assert (
        cmps["count"]["state_class"] == "measurement"
        and cmps["count"]["state_topic"] == "occupancy/cam0/state"
    )
    assert cmps["zone_desk"]["state_topic"] == "occupancy/cam0/zones/desk/count"
    assert cmps["zone_desk"]["state_class"] == "measurement"
    assert cmps["line_door_in"]["state_class"] == cmps["line_door_out"]["state_class"] == "total_increasing"
    assert cmps["line_door_in"]["state_topic"] == "occupancy/cam0/lines/door"
    assert cmps["occupied"]["p"] == "binary_sensor" and cmps["occupied"]["device_class"] == "occupancy"
    assert cmps["phase"]["options"] == ["learning", "proven", "drifted"]
    assert cmps["agreement"]["unit_of_measurement"] == "%"

    # the same ids after a restart: Home Assistant keeps its entities
    with MqttPublisher(hub, config(broker)).start():
        again = discovery_of(broker)
    assert again["cmps"] == cmps


def test_home_assistant_birth_sends_discovery_again(broker: Broker) -> None:
    hub = Hub([lobby(), lobby(camera="cam1")])
    topics = ("homeassistant/device/+/config",)
    with MqttPublisher(hub, config(broker)).start() as pub, Probe(broker, topics) as probe:
        assert probe.wait_topic("homeassistant/device/occupancy_cam1/config")
        mark = probe.mark()
        probe.publish("homeassistant/status", "online")  # Home Assistant (re)started
        assert probe.wait_topic("homeassistant/device/occupancy_cam0/config", after=mark)
        assert probe.wait_topic("homeassistant/device/occupancy_cam1/config", after=mark)
        assert wait_until(lambda: pub.births == 1, 10)
        probe.publish("homeassistant/status", "offline")  # its last will: nothing to do
        time.sleep(0.5)
        assert pub.births == 1


def test_a_camera_and_a_zone_gone_from_the_config_are_removed(broker: Broker) -> None:
    before = Hub([lobby(zones=("desk", "sofa")), lobby(camera="cam1")])
    for camera in ("cam0", "cam1"):
        streaming(before, camera)
        cam = before.get(camera)
        assert cam is not None
        cam.counts.publish(
            snap(2, 2.0, T0, camera=camera, zones=(ZoneFigure("desk", 1, 0, 0), ZoneFigure("sofa", 1, 0, 0)))
        )
    with MqttPublisher(before, config(broker)).start():
        want = {
            "homeassistant/device/occupancy_cam1/config",
            "occupancy/cam1/state",
            "occupancy/cam0/zones/sofa/count",
        }
        assert want <= set(retained(broker, ("#",), lambda got: want <= set(got)))

    foreign = {
        "o": {"name": "another-bridge"},
        "cmps": {"x": {"p": "sensor", "state_topic": "occupancy/cam7/count"}},
    }
    with Probe(broker, ("homeassistant/#",)) as probe:  # not ours, though its name looks like it
        probe.publish("homeassistant/device/occupancy_cam7/config", json.dumps(foreign), retain=True)
    after = Hub([lobby(zones=("desk",))])  # cam1 left the config, cam0 lost its zone "sofa"
    with MqttPublisher(after, config(broker)).start() as pub:
        assert wait_until(lambda: pub.removed_devices == 1, 20)

        def settled(got: dict[str, object]) -> bool:
            return not any(
                t.startswith(("occupancy/cam1/", "homeassistant/device/occupancy_cam1/")) for t in got
            ) and ("occupancy/cam0/zones/sofa/count" not in got)

        found = retained(broker, ("#",), settled)
        assert settled(found), sorted(found)  # cleared: a late subscriber gets nothing for them
        assert (
            json.loads(found["homeassistant/device/occupancy_cam7/config"].payload) == foreign
        )  # left alone
        doc = discovery_of(broker)
        cmps = doc["cmps"]
        assert isinstance(cmps, dict)
        assert cmps["zone_sofa"] == {"p": "sensor"}  # the component alone: Home Assistant removes it
        assert "unique_id" in cmps["zone_desk"]
    # once removed, the next start leaves the stub out
    with MqttPublisher(after, config(broker)).start():
        assert wait_until(lambda: "zone_sofa" not in discovery_of(broker)["cmps"], 20)  # type: ignore[operator]


def test_state_topics_are_set_on_start_from_the_history(broker: Broker, tmp_path: Path) -> None:
    now = time.time()
    store = HistoryStore(tmp_path / "data")
    store.start()
    store.record(snap(4, 3.6, now - 30, lines=(LineFigure("door", 12, 7),)))
    store.close()
    # a previous run left values on the broker that are stale now
    with Probe(broker, ("occupancy/#",)) as probe:
        probe.publish("occupancy/cam0/count", "99", retain=True)
        probe.publish("occupancy/cam0/zones/desk/count", "9", retain=True)
        probe.publish("occupancy/cam0/lines/door", '{"in": 1, "out": 1}', retain=True)
        probe.publish("occupancy/cam1/count", "42", retain=True)
    store = HistoryStore(tmp_path / "data")
    hub = Hub([lobby(), lobby(camera="cam1", zones=(), lines=())])
    try:
        with MqttPublisher(hub, config(broker), store, store.line_totals()).start():

            def fresh(got: dict[str, object]) -> bool:
                count = got.get("occupancy/cam0/count")
                return count is not None and count.payload == b"4" and "occupancy/cam1/count" not in got  # type: ignore[attr-defined]

            found = retained(broker, ("occupancy/#",), fresh)
    finally:
        store.close()
    assert fresh(found), {t: m.payload for t, m in found.items()}
    assert found["occupancy/cam0/zones/desk/count"].payload == b"0"  # nobody is tracked yet
    assert found["occupancy/cam0/lines/door"].json() == {"in": 12, "out": 7}
    state = found["occupancy/cam0/state"].json()
    assert state["count"] == 4 and state["raw"] == 4 and state["state"] == "starting"
    cam1 = found["occupancy/cam1/state"].json()  # no history: the count is unknown, not 42
    assert cam1["count"] is None and cam1["raw"] is None and cam1["timestamp"] is None
