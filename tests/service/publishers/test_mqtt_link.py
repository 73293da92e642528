"""The MQTT link against a real broker: down at start and up later, a full outbox, a wrong password
(a clear error, never the password), TLS with certificates made by the test."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from mosquitto import Broker, Probe, make_tls_files, needs_mosquitto, retained
from polling import wait_until

from service.config.model import MqttConfig
from service.hub import Hub
from service.publishers.mqtt import MqttPublisher
from service.types import CameraInfo, CountSnapshot, LineFigure

pytestmark = [needs_mosquitto, pytest.mark.timeout(120)]

LINK_LOG = "service.publishers.mqtt_link"
T0 = 1_767_268_800.0


def make_hub() -> Hub:
    return Hub([CameraInfo(id="cam0", name="Lobby", source="file:x.mp4", lines=("door",))])


def crossing(i: int) -> CountSnapshot:
    line = LineFigure("door", i + 1, 0, crossings=((i, "in"),), crossed_at=(T0 + i,))
    return CountSnapshot("cam0", 1, 1.0, T0 + i, frame=i, lines=(line,))


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    return tmp_path


def test_broker_down_at_start_keeps_counting_drops_what_does_not_fit_then_connects(
    folder: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG, logger=LINK_LOG)
    broker = Broker(folder / "broker")  # not started: nobody listens on its port
    hub = make_hub()
    cfg = MqttConfig(enabled=True, port=broker.port, outbox=10, reconnect_min_s=0.2, reconnect_max_s=1.0)
    pub = MqttPublisher(hub, cfg).start()
    try:
        assert wait_until(lambda: "connection refused" in hub.degraded.get("mqtt", ""), 20), hub.degraded
        assert hub.outputs["mqtt"] == f"on: mqtt://127.0.0.1:{broker.port} (not connected)"
        assert wait_until(lambda: pub.link.attempts >= 3, 30)  # retrying with the backoff meanwhile
        cam = hub.get("cam0")
        assert cam is not None
        for i in range(25):  # the pipeline's thread: each returns at once, nothing waits for the broker
            cam.counts.publish(crossing(i))
        assert cam.counts.listener_errors == 0
        stats = pub.stats()
        assert stats.dropped == 15 and not stats.connected  # the outbox keeps the newest 10 events
        warnings = [r for r in caplog.records if r.name == LINK_LOG and r.levelno >= logging.WARNING]
        assert len(warnings) == 1 and "connection refused" in warnings[0].getMessage(), caplog.text

        broker.start()
        assert wait_until(lambda: pub.stats().connected, 30), hub.degraded
        assert "mqtt" not in hub.degraded and hub.outputs["mqtt"].endswith("(connected)")
        assert wait_until(lambda: pub.stats().waiting == 0, 20)  # the 10 kept events acknowledged
        found = retained(broker, ("occupancy/#",), lambda got: "occupancy/cam0/lines/door" in got)
        assert found["occupancy/cam0/lines/door"].json() == {"in": 25, "out": 0}
        assert found["occupancy/status"].payload == b"online"
        assert pub.stats().dropped == 15 and pub.stats().published >= 10
    finally:
        pub.close()
        broker.stop()


def test_a_broker_restarted_gets_every_retained_topic_again(folder: Path) -> None:
    broker = Broker(folder / "broker").start()
    hub = make_hub()
    cam = hub.get("cam0")
    assert cam is not None
    cam.counts.publish(crossing(0))
    cfg = MqttConfig(enabled=True, port=broker.port, reconnect_min_s=0.2, reconnect_max_s=1.0)
    with MqttPublisher(hub, cfg) as pub:
        try:
            assert wait_until(lambda: pub.stats().connected, 20)
            broker.kill()  # retained messages are gone with it (no persistence)
            assert wait_until(lambda: "mqtt" in hub.degraded, 20)
            cam.counts.publish(crossing(1))  # meanwhile
            broker.start()
            assert wait_until(lambda: pub.stats().connects == 2, 30)
            want = {
                "occupancy/status",
                "occupancy/cam0/count",
                "occupancy/cam0/state",
                "occupancy/cam0/lines/door",
                "homeassistant/device/occupancy_cam0/config",
            }
            found = retained(broker, ("#",), lambda got: want <= set(got))
            assert want <= set(found), sorted(found)
            assert found["occupancy/cam0/lines/door"].json() == {"in": 2, "out": 0}
        finally:
            broker.stop()


def test_a_wrong_password_is_a_clear_error_and_never_shown(
    folder: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG)  # paho's own lines too
    right, wrong = "Tr0ub4dor-right", "Xq9-wrong-secret"
    broker = Broker(folder / "broker", users={"occupancy": right}).start()
    password = folder / "mqtt.password"
    password.write_text(wrong + "\n")
    hub = make_hub()
    cfg = MqttConfig(
        enabled=True,
        port=broker.port,
        username="occupancy",
        password_file=password,
        reconnect_min_s=0.2,
        reconnect_max_s=1.0,
    )
    try:
        with MqttPublisher(hub, cfg) as pub:
            assert wait_until(lambda: "refused" in hub.degraded.get("mqtt", ""), 20), hub.degraded
            problem = hub.degraded["mqtt"]
            assert "Not authorized" in problem or "Bad user name or password" in problem, problem
            assert "mqtt.password_file" in problem
            assert wait_until(lambda: pub.link.attempts >= 3, 30)
            errors = [r for r in caplog.records if r.name == LINK_LOG and r.levelno >= logging.ERROR]
            assert len(errors) == 1 and "refused" in errors[0].getMessage()

            password.write_text(right + "\n")  # fixed: read again at the next try
            assert wait_until(lambda: pub.stats().connected, 30), hub.degraded
            assert "mqtt" not in hub.degraded
            with Probe(broker, ("occupancy/status",), username="occupancy", password=right) as probe:
                assert probe.wait_topic("occupancy/status", b"online")
        shown = caplog.text + repr(cfg) + str(cfg.model_dump()) + repr(pub.link.state)
        assert right not in shown and wrong not in shown
    finally:
        broker.stop()


def test_a_missing_password_file_is_named_in_health(folder: Path) -> None:
    broker = Broker(folder / "broker", users={"occupancy": "pw"}).start()
    hub = make_hub()
    missing = folder / "nowhere" / "mqtt.password"
    cfg = MqttConfig(
        enabled=True,
        port=broker.port,
        username="occupancy",
        password_file=missing,
        reconnect_min_s=0.2,
        reconnect_max_s=1.0,
    )
    try:
        with MqttPublisher(hub, cfg):
            assert wait_until(lambda: "cannot read mqtt.password_file" in hub.degraded.get("mqtt", ""), 20)
            assert str(missing) in hub.degraded["mqtt"]
    finally:
        broker.stop()


def test_tls_with_a_certificate_made_by_the_test(folder: Path) -> None:
    tls = make_tls_files(folder / "tls")
    other = make_tls_files(folder / "other")  # a CA that did not sign the broker's certificate
    broker = Broker(folder / "broker", tls=tls).start()
    try:
        hub = make_hub()
        cfg = MqttConfig(
            enabled=True, port=broker.port, tls_ca_certs=tls.ca, reconnect_min_s=0.2, reconnect_max_s=1.0
        )
        assert cfg.broker_url == f"mqtts://127.0.0.1:{broker.port}"
        with MqttPublisher(hub, cfg) as pub, Probe(broker, ("occupancy/status",), tls=tls) as probe:
            assert wait_until(lambda: pub.stats().connected, 20), hub.degraded
            assert probe.wait_topic("occupancy/status", b"online")
        untrusted = make_hub()
        cfg = MqttConfig(
            enabled=True, port=broker.port, tls_ca_certs=other.ca, reconnect_min_s=0.2, reconnect_max_s=1.0
        )
        with MqttPublisher(untrusted, cfg):
            assert wait_until(lambda: "TLS" in untrusted.degraded.get("mqtt", ""), 20), untrusted.degraded
            assert "certificate verify failed" in untrusted.degraded["mqtt"]
    finally:
        broker.stop()


def test_tls_files_that_do_not_load_are_named_in_health(folder: Path) -> None:
    hub = make_hub()
    cfg = MqttConfig(
        enabled=True, port=1, tls_ca_certs=folder / "absent-ca.pem", reconnect_min_s=0.2, reconnect_max_s=1.0
    )
    with MqttPublisher(hub, cfg):
        assert wait_until(lambda: "cannot load the TLS files" in hub.degraded.get("mqtt", ""), 20), (
            hub.degraded
        )


def test_tls_insecure_accepts_a_certificate_for_another_name_only_when_set(folder: Path) -> None:
    tls = make_tls_files(folder / "tls", names="DNS:broker.test")  # not 127.0.0.1
    broker = Broker(folder / "broker", tls=tls).start()
    try:
        strict = make_hub()
        cfg = MqttConfig(
            enabled=True, port=broker.port, tls_ca_certs=tls.ca, reconnect_min_s=0.2, reconnect_max_s=1.0
        )
        with MqttPublisher(strict, cfg):
            assert wait_until(lambda: "TLS" in strict.degraded.get("mqtt", ""), 20), strict.degraded
            assert "mismatch" in strict.degraded["mqtt"] or "match" in strict.degraded["mqtt"]
        lax = make_hub()
        with MqttPublisher(lax, cfg.model_copy(update={"tls_insecure": True})) as pub:
            assert wait_until(lambda: pub.stats().connected, 20), lax.degraded
    finally:
        broker.stop()
