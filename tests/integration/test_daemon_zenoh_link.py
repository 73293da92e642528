"""The daemon's Zenoh link in health, ``/metrics``, its status line and its log: a real router (a
zenoh session in router mode, in a child process) killed and restarted, and absent at start."""

from __future__ import annotations

import logging
import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import daemon_media as dm
from children import RouterProcess, free_port
from polling import wait_until

from service.app import Daemon
from service.config.model import CameraConfig, DaemonConfig
from service.systemd_notify import SystemdNotifier

pytestmark = pytest.mark.timeout(180)

KEEPER_LOG = "service.publishers.zenoh_session"


@pytest.fixture(scope="module")
def media(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return dm.clip_and_weights(tmp_path_factory.mktemp("zenoh-link"), frames=15)


@pytest.fixture
def router() -> Iterator[RouterProcess]:
    proc = RouterProcess(free_port())
    yield proc
    proc.stop()


def make_config(media: dict[str, Path], tmp_path: Path, endpoint: str) -> DaemonConfig:
    config = DaemonConfig(
        cameras=[CameraConfig(id="cam0", source=str(media["clip"]), loop=True)], data_dir=tmp_path / "data"
    )
    config.model.weights = media["weights"]
    config.model.detector = "sarm"  # the auto lifecycle has tests of its own
    config.model.detect_hz = 4
    config.zenoh.mode = "client"
    config.zenoh.connect = [endpoint]
    config.zenoh.publish_video = False
    config.http.port = 0
    return config


class Api:
    def __init__(self, port: int | None) -> None:
        assert port is not None
        self.base = f"http://127.0.0.1:{port}"

    def degraded(self) -> dict[str, Any]:
        doc = httpx.get(f"{self.base}/api/v1/health", timeout=5).json()
        return dict(doc["degraded"])

    def gauge(self, name: str) -> float | None:
        for line in httpx.get(f"{self.base}/metrics", timeout=5).text.splitlines():
            if line.startswith(name + " ") or line.startswith(name + "{"):
                return float(line.rsplit(" ", 1)[1])
        return None


def lines(caplog: pytest.LogCaptureFixture, text: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == KEEPER_LOG and text in r.getMessage()]


def test_router_killed_degrades_health_once_logged_then_back(
    media: dict[str, Path], tmp_path: Path, router: RouterProcess, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger=KEEPER_LOG)
    router.start()
    with Daemon(make_config(media, tmp_path, router.endpoint)) as daemon:
        api = Api(daemon.http_port)
        assert wait_until(lambda: api.gauge("occupancy_zenoh_link_up") == 1.0, 30)
        assert "zenoh" not in api.degraded()
        assert api.gauge('occupancy_zenoh_neighbours{kind="router"}') == 1.0
        assert "zenoh up" in daemon.status_line()

        router.kill()  # SIGKILL: no goodbye on the link
        assert wait_until(lambda: "zenoh" in api.degraded(), 30), api.degraded()
        reason = api.degraded()["zenoh"]
        assert "no router or peer" in reason and router.endpoint in reason
        assert api.gauge("occupancy_zenoh_link_up") == 0.0
        assert api.gauge('occupancy_degraded{part="zenoh"}') == 1.0
        assert "zenoh down" in daemon.status_line() and "degraded: zenoh" in daemon.status_line()
        assert daemon.zenoh is not None
        published = daemon.zenoh.stats()["counts_published"]
        assert wait_until(  # the daemon goes on (a dozen passes at 4 Hz) while the redials fail
            lambda: daemon.zenoh.stats()["counts_published"] >= published + 12,
            60,  # type: ignore[union-attr]
        ), daemon.zenoh.stats()
        assert len(lines(caplog, "zenoh link lost")) == 1, caplog.text  # still one line

        router.start()
        assert wait_until(lambda: "zenoh" not in api.degraded(), 30), api.degraded()
        assert api.gauge("occupancy_zenoh_link_up") == 1.0
        assert len(lines(caplog, "zenoh link lost")) == 1
        assert len(lines(caplog, "zenoh link up")) == 2  # at start, and back


def test_no_router_at_start_is_degraded_with_one_warning_until_it_comes(
    media: dict[str, Path], tmp_path: Path, router: RouterProcess, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG, logger=KEEPER_LOG)
    with Daemon(make_config(media, tmp_path, router.endpoint)) as daemon:
        api = Api(daemon.http_port)
        assert wait_until(lambda: "zenoh" in api.degraded(), 30)
        assert "session not open" in api.degraded()["zenoh"]
        assert daemon.zenoh is not None
        assert wait_until(lambda: daemon.zenoh.stats()["session_open_failures"] >= 3, 60)
        warnings = [r for r in caplog.records if r.name == KEEPER_LOG and r.levelno >= logging.WARNING]
        assert len(warnings) == 1 and "not open" in warnings[0].getMessage(), caplog.text
        assert api.gauge("occupancy_zenoh_link_up") == 0.0
        router.start()
        assert wait_until(lambda: "zenoh" not in api.degraded(), 60), api.degraded()
        assert api.gauge("occupancy_zenoh_link_up") == 1.0
        assert len(lines(caplog, "zenoh link up")) == 1


def test_notifier_sends_a_status_line_only_when_it_changes(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(path)
        sock.settimeout(2.0)
        notifier = SystemdNotifier(environ={"NOTIFY_SOCKET": path})
        notifier.start(status="serving 1 camera(s)")
        assert sock.recv(256) == b"READY=1\nSTATUS=serving 1 camera(s)"
        assert not notifier.status("serving 1 camera(s)")
        assert notifier.status("serving 1 camera(s), degraded: zenoh: down")
        assert sock.recv(256) == b"STATUS=serving 1 camera(s), degraded: zenoh: down"
        assert not notifier.status("serving 1 camera(s), degraded: zenoh: down")
        notifier.stop()
        assert sock.recv(256) == b"STOPPING=1"
