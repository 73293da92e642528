"""The daemon on a 512 KiB tmpfs data dir: full at start then freed; and many commits over time.

Real daemon (in-process: pipeline, SQLite, uvicorn on loopback), real tmpfs (skipped without root).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import daemon_media as dm

from service.app import Daemon
from service.config.model import CameraConfig, DaemonConfig
from service.store.history import DB_NAME, WAL_AUTOCHECKPOINT_PAGES

pytestmark = pytest.mark.timeout(240)

WAL_CAP = 32 + (WAL_AUTOCHECKPOINT_PAGES + 8) * (4096 + 24)


def wait(predicate: Callable[[], bool], timeout: float, interval: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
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


def make_config(tmp_path: Path, data_dir: Path, flush_interval_s: float) -> DaemonConfig:
    clip = dm.make_clip(tmp_path / "clip.mp4", frames=15)
    config = DaemonConfig(cameras=[CameraConfig(id="cam0", source=str(clip), loop=True)], data_dir=data_dir)
    config.model.weights = dm.make_constant_weights(tmp_path / "constant.pt")
    config.store.flush_interval_s = flush_interval_s
    config.zenoh.enabled = False
    config.http.port = 0
    return config


def test_full_data_dir_at_start_history_comes_back_without_a_restart(
    small_disk: Path, tmp_path: Path
) -> None:
    filler = fill(small_disk)
    config = make_config(tmp_path, small_disk / "data", 0.2)
    with Daemon(config) as daemon:
        base = f"http://127.0.0.1:{daemon.http_port}"
        health = httpx.get(f"{base}/api/v1/health", timeout=5).json()
        assert health["status"] == "degraded" and "store" in health["degraded"], health
        history = httpx.get(f"{base}/api/v1/cameras/cam0/history", timeout=5)
        assert history.status_code == 503
        time.sleep(3.0)  # a few tries fail while the disk stays full
        assert httpx.get(f"{base}/api/v1/cameras/cam0/history", timeout=5).status_code == 503
        filler.unlink()  # the operator frees space
        assert wait(
            lambda: httpx.get(f"{base}/api/v1/cameras/cam0/history", timeout=5).status_code == 200, 60, 0.5
        ), "history did not come back"
        assert wait(
            lambda: "store" not in httpx.get(f"{base}/api/v1/health", timeout=5).json()["degraded"], 30
        )

        def has_rows() -> bool:
            doc = httpx.get(f"{base}/api/v1/cameras/cam0/history", timeout=5).json()
            return bool(doc["points"])

        assert wait(has_rows, 30, 0.5), "no rows written after the store opened"


def test_tiny_data_dir_keeps_history_over_many_commits(small_disk: Path, tmp_path: Path) -> None:
    """Before the fix the WAL filled this disk after about 116 commits (one page each)."""
    config = make_config(tmp_path, small_disk, 0.02)
    wal = small_disk / f"{DB_NAME}-wal"
    largest = 0
    with Daemon(config) as daemon:
        store = daemon.store
        assert store is not None

        def enough() -> bool:
            nonlocal largest
            largest = max(largest, wal.stat().st_size if wal.exists() else 0)
            assert "store" not in daemon.hub.degraded, daemon.hub.degraded
            return store.acknowledged >= 400  # one row per commit: 400 commits

        assert wait(enough, 200, 0.02), f"only {store.acknowledged} commits"
    assert largest <= WAL_CAP, f"WAL reached {largest} bytes (cap {WAL_CAP})"
    assert store.failures == 0
