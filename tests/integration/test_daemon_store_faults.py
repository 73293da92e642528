"""The daemon with its data dir on a tiny tmpfs: history writes fail, it keeps serving, says so, recovers."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import tmpfs
from polling import wait_until
from tmpfs import daemon_config, fill

from service.app import Daemon

small_disk = tmpfs.small_disk  # the fixture: a 512 KiB tmpfs (root only)


def test_disk_full_degrades_and_recovers(small_disk: Path, tmp_path: Path) -> None:
    config = daemon_config(tmp_path, small_disk, flush_interval_s=0.2)
    with Daemon(config) as daemon:
        store = daemon.store
        assert store is not None
        assert wait_until(lambda: store.acknowledged >= 1, 20)
        filler = fill(small_disk)
        assert wait_until(lambda: "store" in daemon.hub.degraded, 20), "history writes did not fail"
        cam = daemon.hub.get("cam0")
        assert cam is not None
        encoded = cam.counters.frames_encoded
        runs = cam.counters.detections_run
        assert wait_until(  # still serving while the writes fail
            lambda: cam.counters.frames_encoded > encoded and cam.counters.detections_run > runs, 30
        ), "the pipeline stopped while the history writes failed"
        if daemon.http_port is not None:
            health = httpx.get(f"http://127.0.0.1:{daemon.http_port}/api/v1/health", timeout=5).json()
            assert "store" in str(health)
        assert store.pending > 0 or store.reserve_released  # failing, or writing into the reserve
        filler.unlink()
        freed = int(time.time())
        assert wait_until(lambda: "store" not in daemon.hub.degraded, 20), "history did not recover"
        assert wait_until(lambda: store.pending <= 2, 30)

        def written_since_freed() -> bool:
            newest = store.query("cam0", 0, time.time() + 10)
            return bool(newest) and newest[-1].start >= freed

        assert wait_until(written_since_freed, 30), "no row of after the disk was freed was written"
