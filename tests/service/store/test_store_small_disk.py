"""The history store on small and full disks: a capped WAL, a reserve, and opening late.

Real SQLite on a real 512 KiB tmpfs (skipped where a tmpfs cannot be mounted); the data dir that
cannot be opened at all is a plain file where the folder should be.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

import pytest
import tmpfs
from polling import wait_until
from tmpfs import fill

from service.errors import StoreError
from service.store import HistoryStore
from service.store.history import DB_NAME, RESERVE_BYTES, RESERVE_NAME, WAL_AUTOCHECKPOINT_PAGES
from service.types import CountSnapshot

small_disk = tmpfs.small_disk  # the fixture: a 512 KiB tmpfs (root only)

WAL_FRAME = 4096 + 24
WAL_CAP = 32 + (WAL_AUTOCHECKPOINT_PAGES + 8) * WAL_FRAME
"""The WAL header plus the checkpoint threshold plus one small transaction's frames."""


def snap(camera: str, t: float, count: int) -> CountSnapshot:
    return CountSnapshot(camera, count, float(count), t, 0)


def wal_bytes(data: Path) -> int:
    wal = data / f"{DB_NAME}-wal"
    return wal.stat().st_size if wal.exists() else 0


def integrity(data: Path) -> str:
    conn = sqlite3.connect(data / DB_NAME)
    try:
        return str(conn.execute("PRAGMA integrity_check").fetchone()[0])
    finally:
        conn.close()


def test_wal_stays_under_its_cap_over_many_commits_on_a_512k_disk(small_disk: Path) -> None:
    """Before the fix the WAL grew one page per commit and filled this disk after ~116 commits."""
    states: list[str | None] = []
    store = HistoryStore(small_disk, on_degraded=states.append)
    t0 = 1_700_000_000
    largest = 0
    try:
        for s in range(1500):  # one row per commit: what the writer does every second
            store.record(snap("cam0", t0 + s, s % 7))
            assert store.flush(), f"commit {s} failed: {store.degraded}"
            largest = max(largest, wal_bytes(small_disk))
        assert largest <= WAL_CAP, f"WAL reached {largest} bytes (cap {WAL_CAP})"
        assert states == []
        assert store.row_count() == 1500
        assert store.checkpoint()
        assert wal_bytes(small_disk) == 0  # TRUNCATE leaves an empty WAL
    finally:
        store.close()
    assert integrity(small_disk) == "ok"


def test_a_full_disk_gives_up_the_reserve_and_history_goes_on(small_disk: Path) -> None:
    states: list[str | None] = []
    store = HistoryStore(small_disk, on_degraded=states.append, retention_days=3650)
    reserve = small_disk / RESERVE_NAME
    assert reserve.stat().st_size == RESERVE_BYTES
    t0 = 1_700_000_000
    written = 0
    try:
        for _ in range(10):
            store.record(snap("cam0", t0 + written, 1))
            written += 1
            assert store.flush()
        filler = fill(small_disk)  # something else fills the disk
        failed = False
        for _ in range(200):  # batches of 100 rows: the database must grow, and cannot
            for _ in range(100):
                store.record(snap("cam0", t0 + written, 2))
                written += 1
            if not store.flush():
                failed = True
                break
        assert failed, "the disk never filled"
        assert states and states[-1] is not None and "full" in states[-1]
        assert not reserve.exists() and store.reserve_released
        assert store.flush(), store.degraded  # the reserve's space: the pending batch goes in
        assert store.pending == 0
        assert store.degraded is not None and "reserve" in store.degraded  # health still says so
        filler.unlink()  # space comes back
        store.record(snap("cam0", t0 + written, 3))
        written += 1
        assert store.flush()
        assert states[-1] is None
        assert reserve.stat().st_size == RESERVE_BYTES and not store.reserve_released
        assert store.row_count() == written == store.acknowledged
    finally:
        store.close()
    assert integrity(small_disk) == "ok"


def test_a_data_dir_that_cannot_be_opened_is_retried_until_it_can(tmp_path: Path) -> None:
    blocker = tmp_path / "data"
    blocker.write_text("not a folder")
    states: list[str | None] = []
    store = HistoryStore(blocker, flush_interval_s=0.05, on_degraded=states.append, open_retry=lambda: 0.05)
    try:
        assert not store.opened
        assert states and states[0] is not None and "cannot open the history database" in states[0]
        with pytest.raises(StoreError, match="not open yet"):
            store.query("cam0", 0, 10)
        t0 = int(time.time()) - 60  # inside the retention period: the writer enforces it once open
        for s in range(5):
            store.record(snap("cam0", t0 + s, s))
        store.start()
        assert wait_until(lambda: store.open_attempts >= 4, 20)
        assert not store.opened and store.pending == 5
        blocker.unlink()  # the operator fixes the data dir
        assert wait_until(lambda: store.opened and store.pending == 0, 30), store.open_error
        assert states[-1] is None
        assert [p.count for p in store.query("cam0", t0, t0 + 10)] == [0.0, 1.0, 2.0, 3.0, 4.0]
    finally:
        store.close()


def test_a_full_disk_at_start_opens_once_space_is_freed(small_disk: Path) -> None:
    filler = fill(small_disk)  # full before the first start: no database, no reserve yet
    states: list[str | None] = []
    store = HistoryStore(
        small_disk / "history", flush_interval_s=0.05, on_degraded=states.append, open_retry=lambda: 0.1
    )
    try:
        assert not store.opened and states and states[0] is not None
        store.start()
        store.record(snap("cam0", 1_700_000_000, 4))
        assert wait_until(lambda: store.open_attempts >= 3, 20)
        assert not store.opened
        filler.unlink()
        assert wait_until(lambda: store.opened and store.acknowledged == 1, 30), store.open_error
        assert states[-1] is None
        assert (small_disk / "history" / RESERVE_NAME).exists()
    finally:
        store.close()


def test_a_leftover_reserve_lets_the_store_open_on_a_full_disk(small_disk: Path) -> None:
    t0 = 1_700_000_000
    first = HistoryStore(small_disk, retention_days=3650)
    for s in range(20):
        first.record(snap("cam0", t0 + s, s))
    assert first.flush()
    first.close()
    assert (small_disk / RESERVE_NAME).exists()
    fill(small_disk)
    store = HistoryStore(small_disk, retention_days=3650)  # no retry: it must open now
    try:
        assert store.opened
        assert len(store.query("cam0", t0, t0 + 20)) == 20  # old rows intact
    finally:
        store.close()
