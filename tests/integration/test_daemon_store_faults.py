"""The daemon with its data dir on a tiny tmpfs: history writes fail, it keeps serving, says so, recovers."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import daemon_media as dm

from service.app import Daemon
from service.config.model import CameraConfig, DaemonConfig


def wait(predicate, timeout: float) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return bool(predicate())


@pytest.fixture
def small_disk(tmp_path: Path):  # type: ignore[no-untyped-def]
    path = tmp_path / "small"
    path.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    result = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(path)], capture_output=True
    )
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    yield path
    subprocess.run(["umount", "-l", str(path)], check=False)


def fill(path: Path) -> Path:
    filler = path / "filler"
    with open(filler, "wb", buffering=0) as fh:
        try:
            while True:
                fh.write(b"\0" * 1024)
        except OSError:
            pass
    return filler


def test_disk_full_degrades_and_recovers(small_disk: Path, tmp_path: Path) -> None:
    clip = dm.make_clip(tmp_path / "clip.mp4", frames=15)
    config = DaemonConfig(cameras=[CameraConfig(id="cam0", source=str(clip), loop=True)], data_dir=small_disk)
    config.model.weights = dm.make_constant_weights(tmp_path / "constant.pt")
    config.store.flush_interval_s = 0.2
    config.zenoh.enabled = False
    config.http.port = 0
    with Daemon(config) as daemon:
        store = daemon.store
        assert store is not None
        assert wait(lambda: store.acknowledged >= 1, 20)
        filler = fill(small_disk)
        assert wait(lambda: "store" in daemon.hub.degraded, 20), "history writes did not fail"
        cam = daemon.hub.get("cam0")
        assert cam is not None
        encoded = cam.counters.frames_encoded
        runs = cam.counters.detections_run
        time.sleep(1.0)
        assert cam.counters.frames_encoded > encoded and cam.counters.detections_run > runs  # still serving
        if daemon.http_port is not None:
            health = httpx.get(f"http://127.0.0.1:{daemon.http_port}/api/v1/health", timeout=5).json()
            assert "store" in str(health)
        assert store.pending > 0 or store.reserve_released  # failing, or writing into the reserve
        filler.unlink()
        assert wait(lambda: "store" not in daemon.hub.degraded, 20), "history did not recover"
        assert wait(lambda: store.pending <= 2, 5)
        newest = store.query("cam0", 0, time.time() + 10)
        assert newest and newest[-1].start >= int(time.time()) - 3
