"""SQLite history: batched writes, buckets, retention, a full disk, and a process killed mid-write."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from polling import wait_until

from service.store import HistoryStore
from service.store.history import DB_NAME
from service.types import CountSnapshot


def snap(camera: str, t: float, count: int, smoothed: float | None = None) -> CountSnapshot:
    return CountSnapshot(camera, count, float(count if smoothed is None else smoothed), t, 0)


def test_one_row_per_camera_per_second_last_wins(tmp_path: Path) -> None:
    store = HistoryStore(tmp_path, flush_interval_s=60)
    for i, count in enumerate([1, 2, 3]):
        store.record(snap("a", 1000.1 + i * 0.3, count))  # all in second 1000
    store.record(snap("a", 1001.5, 7))
    store.record(snap("b", 1000.2, 9))
    assert store.pending == 3
    assert store.flush()
    rows = store.query("a", 0, 2000)
    assert [(p.start, p.count, p.samples) for p in rows] == [(1000.0, 3.0, 1), (1001.0, 7.0, 1)]
    assert [p.count for p in store.query("b", 0, 2000)] == [9.0]
    assert store.query("a", 1001, 1002)[0].count == 7.0  # since <= start < until
    assert store.query("a", 1000.5, 1001) == []
    store.close()


def test_step_buckets_give_mean_min_max(tmp_path: Path) -> None:
    store = HistoryStore(tmp_path)
    for s in range(120):
        store.record(snap("a", 10_000 + s, s % 10, smoothed=5.0))
    store.flush()
    buckets = store.query("a", 10_000, 10_120, step=60)
    assert len(buckets) == 2
    first = buckets[0]
    assert first.start == 10_000 and first.samples == 60
    assert first.minimum == 0 and first.maximum == 9 and first.count == pytest.approx(4.5)
    assert first.smoothed == pytest.approx(5.0)
    assert len(store.query("a", 10_000, 10_120, limit=7)) == 7
    store.close()


def test_writer_thread_commits_and_close_flushes(tmp_path: Path) -> None:
    store = HistoryStore(tmp_path, flush_interval_s=0.1)
    store.start()
    store.record(snap("a", time.time(), 4))
    assert wait_until(lambda: store.acknowledged >= 1, 30, 0.02), "the writer thread never committed"
    assert store.acknowledged == 1 and store.pending == 0
    store.record(snap("a", time.time() + 5, 5))
    store.close()  # flushes what is pending
    conn = sqlite3.connect(tmp_path / DB_NAME)
    assert conn.execute("SELECT COUNT(*) FROM counts").fetchone()[0] == 2
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_retention_deletes_old_rows(tmp_path: Path) -> None:
    now = 1_700_000_000.0
    store = HistoryStore(tmp_path, retention_days=1, clock=lambda: now)
    store.record(snap("a", now - 2 * 86_400, 1))
    store.record(snap("a", now - 100, 2))
    store.flush()
    assert store.enforce_retention() == 1
    assert [p.count for p in store.query("a", 0, now)] == [2.0]
    store.close()


def mount_tmpfs(path: Path, size: str) -> None:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    result = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True
    )
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")


def test_disk_full_degrades_keeps_rows_and_recovers(tmp_path: Path) -> None:
    data = tmp_path / "small"
    mount_tmpfs(data, "256k")
    try:
        states: list[str | None] = []
        store = HistoryStore(data, on_degraded=states.append)
        filler = data / "filler"
        with open(filler, "wb", buffering=0) as fh:  # fill the disk
            try:
                while True:
                    fh.write(b"\0" * 4096)
            except OSError:
                pass
        t0 = 1_000_000
        for s in range(3000):
            store.record(snap("a", t0 + s, s % 7))
        assert not store.flush()
        assert states and states[-1] is not None and "full" in states[-1]
        assert store.pending == 3000  # nothing acknowledged is lost; nothing pending dropped
        filler.unlink()  # space comes back
        assert store.flush()
        assert states[-1] is None
        assert len(store.query("a", t0, t0 + 3000)) == 3000
        store.close()
        conn = sqlite3.connect(data / DB_NAME)
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        conn.close()
    finally:
        subprocess.run(["umount", "-l", str(data)], check=False)


def test_sigkill_loses_no_acknowledged_row(tmp_path: Path) -> None:
    """A child writes and prints each acknowledged total; we kill -9 it and check the file."""
    script = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {str(Path.cwd())!r})
        from service.store import HistoryStore
        from service.types import CountSnapshot
        store = HistoryStore(sys.argv[1], flush_interval_s=0.05)
        store.start()
        s = 0
        last = -1
        t0 = int(time.time()) - 86_400  # inside the retention period
        while True:
            for _ in range(50):
                store.record(CountSnapshot("a", s % 9, 1.0, t0 + s, 0)); s += 1
            if store.acknowledged != last:
                last = store.acknowledged
                print(last, flush=True)
            time.sleep(0.005)
        """
    )
    child = subprocess.Popen([sys.executable, "-c", script, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    acknowledged = 0
    deadline = time.monotonic() + 20
    while acknowledged < 3000 and time.monotonic() < deadline:
        acknowledged = int(child.stdout.readline())
    child.kill()
    child.wait()
    assert acknowledged >= 3000
    conn = sqlite3.connect(tmp_path / DB_NAME)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert conn.execute("SELECT COUNT(*) FROM counts").fetchone()[0] >= acknowledged
    conn.close()


def test_unusable_data_dir_is_a_store_error(tmp_path: Path) -> None:
    from service.errors import StoreError

    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    with pytest.raises(StoreError, match="cannot open the history database"):
        HistoryStore(blocker)
