"""The daemon on a 512 KiB tmpfs data dir: full at start then freed; and many commits over time.

Real daemon (in-process: pipeline, SQLite, uvicorn on loopback), real tmpfs (skipped without root).
"""

from __future__ import annotations

import sys
from pathlib import Path

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import tmpfs
from polling import wait_until
from tmpfs import daemon_config, fill

from service.app import Daemon
from service.store.history import DB_NAME, WAL_AUTOCHECKPOINT_PAGES

small_disk = tmpfs.small_disk  # the fixture: a 512 KiB tmpfs (root only)

pytestmark = pytest.mark.timeout(240)

WAL_CAP = 32 + (WAL_AUTOCHECKPOINT_PAGES + 8) * (4096 + 24)


def test_full_data_dir_at_start_history_comes_back_without_a_restart(
    small_disk: Path, tmp_path: Path
) -> None:
    filler = fill(small_disk)
    config = daemon_config(tmp_path, small_disk / "data", 0.2)
    with Daemon(config) as daemon:
        base = f"http://127.0.0.1:{daemon.http_port}"
        health = httpx.get(f"{base}/api/v1/health", timeout=5).json()
        assert health["status"] == "degraded" and "store" in health["degraded"], health
        history = httpx.get(f"{base}/api/v1/cameras/cam0/history", timeout=5)
        assert history.status_code == 503
        store = daemon.store
        assert store is not None and not store.opened
        tries = store.open_attempts
        assert wait_until(lambda: store.open_attempts >= tries + 2, 60), "the store stopped trying to open"
        assert httpx.get(f"{base}/api/v1/cameras/cam0/history", timeout=5).status_code == 503
        filler.unlink()  # the operator frees space
        assert wait_until(
            lambda: httpx.get(f"{base}/api/v1/cameras/cam0/history", timeout=5).status_code == 200, 60, 0.5
        ), "history did not come back"
        assert wait_until(
            lambda: "store" not in httpx.get(f"{base}/api/v1/health", timeout=5).json()["degraded"], 30
        )

        def has_rows() -> bool:
            doc = httpx.get(f"{base}/api/v1/cameras/cam0/history", timeout=5).json()
            return bool(doc["points"])

        assert wait_until(has_rows, 30, 0.5), "no rows written after the store opened"


def test_tiny_data_dir_keeps_history_over_many_commits(small_disk: Path, tmp_path: Path) -> None:
    """Before the fix the WAL filled this disk after about 116 commits (one page each)."""
    config = daemon_config(tmp_path, small_disk, 0.02)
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

        assert wait_until(enough, 200, 0.02), f"only {store.acknowledged} commits"
    assert largest <= WAL_CAP, f"WAL reached {largest} bytes (cap {WAL_CAP})"
    assert store.failures == 0
