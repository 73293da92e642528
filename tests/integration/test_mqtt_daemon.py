"""The daemon with MQTT on, against a real broker (Debian's mosquitto on a loopback port): the states
equal the HTTP API's, health and /metrics show the link, a broker stopped for 20 s and back (counting
goes on meanwhile), and ``occupancy serve`` as a process: ``offline`` after SIGTERM and, through the
last will, after SIGKILL; the password in neither its log nor ``config check --print``."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import daemon_media as dm
from children import Child
from mosquitto import Broker, Probe, needs_mosquitto, retained
from polling import wait_until

from service.app import Daemon
from service.config.model import CameraConfig, DaemonConfig
from service.types import people_count

pytestmark = [needs_mosquitto, pytest.mark.timeout(300)]

OUTAGE_S = 20.0
"""How long the broker stays away (the issue's figure); nothing is timed against it."""


@pytest.fixture(scope="module")
def media(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return dm.clip_and_weights(tmp_path_factory.mktemp("mqtt"), frames=15)


class Api:
    def __init__(self, port: int | None) -> None:
        assert port is not None
        self.base = f"http://127.0.0.1:{port}"

    def get(self, path: str) -> Any:
        return httpx.get(self.base + path, timeout=10).json()

    def metric(self, name: str) -> float | None:
        for line in httpx.get(f"{self.base}/metrics", timeout=10).text.splitlines():
            if line.startswith(name + " ") or line.startswith(name + "{"):
                return float(line.rsplit(" ", 1)[1])
        return None


def make_config(media: dict[str, Path], tmp_path: Path, port: int) -> DaemonConfig:
    camera = CameraConfig(
        id="cam0",
        name="Lobby",
        source=str(media["clip"]),
        loop=True,
        zones=[{"type": "circle", "id": "desk", "cx": 160, "cy": 160, "r": 150}],  # type: ignore[list-item]
        lines=[{"id": "door", "points": [[0, 160], [320, 160]]}],  # type: ignore[list-item]
    )
    config = DaemonConfig(cameras=[camera], data_dir=tmp_path / "data")
    config.model.weights = media["weights"]
    config.model.detector = "sarm"  # the auto lifecycle has tests of its own
    config.model.detect_hz = 2
    config.zenoh.enabled = False
    config.http.port = 0
    config.mqtt.enabled = True
    config.mqtt.port = port
    config.mqtt.reconnect_max_s = 5.0
    return config


def test_states_equal_the_api_and_survive_a_broker_stopped_for_a_while(
    media: dict[str, Path], tmp_path: Path
) -> None:
    broker = Broker(tmp_path / "broker").start()
    try:
        with (
            Daemon(make_config(media, tmp_path, broker.port)) as daemon,
            Probe(broker, ("occupancy/#",)) as probe,
        ):
            api = Api(daemon.http_port)
            assert probe.wait_for(
                lambda m: m.topic == "occupancy/cam0/state" and m.json()["count"] is not None, 60
            )
            # the API's count and the MQTT state of the same detection pass
            doc = api.get("/api/v1/cameras/cam0/count")
            state = probe.wait_for(
                lambda m: m.topic == "occupancy/cam0/state" and m.json()["timestamp"] == doc["timestamp"], 30
            )
            assert state is not None, doc
            assert state.json() == {
                "v": 1,
                "camera": "cam0",
                "count": people_count(doc["smoothed"]),
                "raw": doc["count"],
                "timestamp": doc["timestamp"],
                "state": api.get("/api/v1/cameras/cam0")["state"],
                "counting": doc["counting"],
            }
            count = probe.last("occupancy/cam0/count")
            assert count is not None and int(count.payload) == people_count(doc["smoothed"])
            zones = {z["zone"]: z["count"] for z in api.get("/api/v1/cameras/cam0/zones")["zones"]}
            assert probe.wait_topic("occupancy/cam0/zones/desk/count", str(zones["desk"]).encode(), 30)
            health = api.get("/api/v1/health")
            assert health["outputs"]["mqtt"] == f"on: mqtt://127.0.0.1:{broker.port} (connected)"
            assert "mqtt" not in health["degraded"]
            assert api.metric("occupancy_mqtt_connected") == 1.0

            broker.stop()
            assert wait_until(lambda: "mqtt" in api.get("/api/v1/health")["degraded"], 30)
            assert api.metric("occupancy_mqtt_connected") == 0.0
            cam = daemon.hub.get("cam0")
            assert cam is not None
            passes, stamps = cam.counters.detections_run, set()
            end = time.monotonic() + OUTAGE_S
            while time.monotonic() < end:  # nothing waits for the broker: counts go on, the API answers
                stamps.add(api.get("/api/v1/cameras/cam0/count")["timestamp"])
                time.sleep(0.5)
            assert cam.counters.detections_run > passes and len(stamps) > 3

            broker.start()  # the same port, empty: it kept no retained message
            assert wait_until(lambda: api.metric("occupancy_mqtt_connected") == 1.0, 60)
            assert "mqtt" not in api.get("/api/v1/health")["degraded"]
            assert api.metric("occupancy_mqtt_connects_total") == 2.0
            want = {
                "occupancy/status",
                "occupancy/cam0/count",
                "occupancy/cam0/state",
                "occupancy/cam0/zones/desk/count",
                "occupancy/cam0/lines/door",
                "homeassistant/device/occupancy_cam0/config",
            }
            found = retained(broker, ("#",), lambda got: want <= set(got))
            assert want <= set(found), sorted(found)
            assert found["occupancy/status"].payload == b"online"
            assert api.metric("occupancy_mqtt_dropped_total") == 0.0
    finally:
        broker.stop()


def serve(config: Path, port: int) -> Child:
    args = [
        sys.executable,
        "-m",
        "service",
        "-v",
        "serve",
        "--config",
        str(config),
        "--mqtt",
        f"127.0.0.1:{port}",
        "--detector",
        "sarm",
    ]
    return Child(args).start(timeout=120)


def test_serve_says_offline_on_sigterm_and_through_its_last_will_on_sigkill(
    media: dict[str, Path], tmp_path: Path
) -> None:
    secret = "Hx7-mqtt-very-secret"
    broker = Broker(tmp_path / "broker", users={"occupancy": secret}).start()
    password = tmp_path / "mqtt.password"
    password.write_text(secret + "\n")
    config = tmp_path / "daemon.yaml"
    config.write_text(f"""
cameras:
  - id: lobby
    source: {media["clip"]}
    loop: true
model:
  weights: {media["weights"]}
  detect_hz: 2
zenoh: {{enabled: false}}
http: {{port: 0}}
mqtt:
  username: occupancy
  password_file: {password}
data_dir: {tmp_path / "data"}
""")
    try:
        with Probe(
            broker, ("occupancy/status", "occupancy/lobby/state"), username="occupancy", password=secret
        ) as probe:
            daemon = serve(config, broker.port)
            assert daemon.first_line.startswith("serving http://")
            assert probe.wait_topic("occupancy/status", b"online", 60), daemon.stderr_tail()
            assert probe.wait_topic("occupancy/lobby/state", timeout=60)
            mark = probe.mark()
            daemon.stop()  # SIGTERM
            assert daemon.proc is not None and daemon.proc.returncode == 0, daemon.stderr_tail()
            assert probe.wait_topic("occupancy/status", b"offline", 30, after=mark)
            log = daemon.stderr_tail(100000)
            assert "mqtt: connected to mqtt://127.0.0.1" in log and secret not in log

            mark = probe.mark()
            killed = serve(config, broker.port)
            assert probe.wait_topic("occupancy/status", b"online", 60, after=mark), killed.stderr_tail()
            mark = probe.mark()
            killed.kill()  # SIGKILL: no goodbye; the broker publishes the last will
            assert probe.wait_topic("occupancy/status", b"offline", 60, after=mark)
            assert secret not in killed.stderr_tail(100000)
        login = {"username": "occupancy", "password": secret}
        found = retained(broker, ("occupancy/status",), lambda got: bool(got), timeout=10, **login)
        assert found["occupancy/status"].payload == b"offline"
        printed = subprocess.run(
            [sys.executable, "-m", "service", "config", "check", "--print", str(config)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        assert str(password) in printed and secret not in printed
    finally:
        broker.stop()
