"""A weights file that stops loading: health and /metrics say so, a start runs on its last good copy.

Real daemons (in-process, uvicorn on loopback; and ``occupancy serve`` as a process), real weights
files corrupted on disk, the real watcher.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import daemon_media as dm
from polling import wait_until

from service.app import Daemon
from service.config.model import CameraConfig, DaemonConfig
from service.weights_store import FOLDER, INDEX

REPO = Path(__file__).resolve().parents[2]
CORRUPT = b"not a weights file"

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def media(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return dm.clip_and_weights(tmp_path_factory.mktemp("fallback"), frames=30)


def config_for(media: dict[str, Path], root: Path, *, own: Path | None = None) -> DaemonConfig:
    """``cam0`` on the model section's ``root/site.pt``, and with ``own`` a camera ``lobby`` on its own file."""
    cameras = [CameraConfig(id="cam0", source=str(media["clip"]), loop=True)]
    if own is not None:
        cameras.append(CameraConfig(id="lobby", source=str(media["clip"]), loop=True, weights=own))
    config = DaemonConfig(cameras=cameras, data_dir=root / "data")
    config.model.detector = "sarm"
    config.model.weights = root / "site.pt"
    config.zenoh.enabled = False
    config.http.port = 0
    return config


def health(daemon: Daemon) -> dict[str, Any]:
    doc: dict[str, Any] = httpx.get(f"http://127.0.0.1:{daemon.http_port}/api/v1/health", timeout=5).json()
    return doc


def metrics(daemon: Daemon) -> str:
    return httpx.get(f"http://127.0.0.1:{daemon.http_port}/metrics", timeout=5).text


def counting(daemon: Daemon, camera: str) -> bool:
    cam = daemon.hub.get(camera)
    assert cam is not None
    runs = cam.counters.detections_run
    return bool(wait_until(lambda: cam.counters.detections_run > runs + 2, 30))


def replace_atomically(source: Path, target: Path) -> None:
    tmp = target.with_name(f".{target.name}.tmp")
    shutil.copy(source, tmp)
    os.replace(tmp, target)  # as `occupancy adapt` writes


def test_a_file_corrupted_while_serving_turns_health_degraded_until_a_good_one_returns(
    media: dict[str, Path], tmp_path: Path
) -> None:
    config = config_for(media, tmp_path)
    live = tmp_path / "site.pt"
    shutil.copy(media["weights"], live)
    with Daemon(config) as daemon:
        assert daemon.weights_watcher is not None
        assert counting(daemon, "cam0")
        assert health(daemon)["status"] == "ok"
        index = json.loads((config.data_dir / FOLDER / INDEX).read_text())["files"]
        assert str(live.absolute()) in index  # the file that loaded has a last good copy

        live.write_bytes(CORRUPT)
        assert wait_until(lambda: "weights" in health(daemon)["degraded"], 30), health(daemon)
        doc = health(daemon)
        assert doc["status"] == "degraded"
        reason = doc["degraded"]["weights"]
        assert str(live) in reason and "not a readable weights file" in reason, reason
        assert 'occupancy_weights_failing{detector="model"} 1.0' in metrics(daemon)
        assert counting(daemon, "cam0")  # on the weights it loaded before

        replace_atomically(media["weights"], live)
        assert wait_until(lambda: health(daemon)["status"] == "ok", 30), health(daemon)
        assert "occupancy_weights_failing{" not in metrics(daemon)


def test_a_start_on_corrupt_files_runs_on_their_last_good_copies_degraded(
    media: dict[str, Path], tmp_path: Path
) -> None:
    own = tmp_path / "lobby.pt"
    for path in (tmp_path / "site.pt", own):
        shutil.copy(media["weights"], path)
    config = config_for(media, tmp_path, own=own)
    with Daemon(config) as daemon:
        assert counting(daemon, "cam0") and counting(daemon, "lobby")

    for path in (tmp_path / "site.pt", own):
        path.write_bytes(CORRUPT)
    with Daemon(config_for(media, tmp_path, own=own)) as daemon:
        assert counting(daemon, "cam0") and counting(daemon, "lobby")
        degraded = health(daemon)["degraded"]
        for part, path in (("weights", tmp_path / "site.pt"), ("weights:lobby", own)):
            assert str(path) in degraded[part] and "last good copy" in degraded[part], degraded
        text = metrics(daemon)
        assert 'occupancy_weights_failing{detector="lobby"} 1.0' in text, text
        assert 'occupancy_weights_failing{detector="model"} 1.0' in text, text

        replace_atomically(media["weights"], own)  # the camera's file is fixed; the model's is not
        assert wait_until(lambda: "weights:lobby" not in health(daemon)["degraded"], 30)
        assert "weights" in health(daemon)["degraded"]


def serve(weights: Path, data_dir: Path, clip: Path) -> subprocess.Popen[str]:
    """``occupancy serve`` on ``clip`` with these weights and data dir, HTTP on a free loopback port."""
    flags = ["--source", str(clip), "--loop", "--detector", "sarm", "--weights", str(weights)]
    flags += ["--data-dir", str(data_dir), "--http", "127.0.0.1:0"]
    return subprocess.Popen(
        [sys.executable, "-m", "service", "serve", *flags],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def test_serve_on_a_corrupt_file_exits_2_without_a_good_copy_and_serves_degraded_with_one(
    media: dict[str, Path], tmp_path: Path
) -> None:
    weights = tmp_path / "site.pt"
    weights.write_bytes(CORRUPT)
    proc = serve(weights, tmp_path / "fresh", media["clip"])
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err[-2000:]
    assert str(weights) in err and "no last good copy" in err, err[-2000:]

    shutil.copy(media["weights"], weights)
    with Daemon(config_for(media, tmp_path)):
        pass  # a run on the good file keeps its copy
    weights.write_bytes(CORRUPT)
    proc = serve(weights, tmp_path / "data", media["clip"])
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        ended = "" if line else (proc.stderr.read() if proc.stderr else "")
        assert line.startswith("serving http://"), line + ended[-2000:]
        url = line.split()[1].rstrip("/")
        doc = httpx.get(f"{url}/api/v1/health", timeout=5).json()
        assert doc["status"] == "degraded" and "last good copy" in doc["degraded"]["weights"], doc
        assert wait_until(
            lambda: httpx.get(f"{url}/api/v1/cameras/cam0/count", timeout=5).json()["count"] is not None, 60
        ), "no count on the last good copy"
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=30)
    assert proc.returncode == 0
