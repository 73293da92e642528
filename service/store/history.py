"""SQLite count history: ``record`` on the frame path is a dict update; a writer thread commits batches.

Table ``counts(camera, ts, count, smoothed)``, primary key ``(camera, ts)``, ``ts`` a whole second
(epoch, UTC). The last snapshot of a second wins. A batch is committed every ``flush_interval_s``;
a row is *acknowledged* once its batch is committed (``acknowledged`` counts them). On SIGKILL at most
the rows of the batch not yet committed are lost (``flush_interval_s`` seconds of counts). When a
write fails (disk full, read-only) the rows stay pending (bounded: the oldest seconds are dropped past
``max_pending`` and counted in ``dropped``), ``on_degraded(reason)`` is called, and the writer retries
each interval; ``on_degraded(None)`` when a write succeeds again.
"""

from __future__ import annotations

import contextlib
import logging
import math
import sqlite3
import threading
import time
from collections.abc import Callable
from pathlib import Path

from service.errors import StoreError
from service.types import CameraId, CountSnapshot, HistoryPoint

log = logging.getLogger(__name__)

DB_NAME = "history.sqlite3"
RETENTION_CHECK_S = 600.0
"""How often old rows are deleted (seconds)."""

SCHEMA = """
CREATE TABLE IF NOT EXISTS counts (
    camera TEXT NOT NULL,
    ts INTEGER NOT NULL,
    count INTEGER NOT NULL,
    smoothed REAL NOT NULL,
    PRIMARY KEY (camera, ts)
) WITHOUT ROWID;
"""


class HistoryStore:
    """The history database in ``data_dir``; implements ``service.types.HistoryReader``."""

    def __init__(
        self,
        data_dir: Path,
        *,
        retention_days: float = 30.0,
        flush_interval_s: float = 1.0,
        on_degraded: Callable[[str | None], None] | None = None,
        max_pending: int = 100_000,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.path = Path(data_dir) / DB_NAME
        self.retention_s = retention_days * 86_400.0
        self.flush_interval_s = flush_interval_s
        self.on_degraded = on_degraded
        self.max_pending = max_pending
        self.clock = clock
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = self._connect()
            self._writer.executescript(SCHEMA)
        except (OSError, sqlite3.Error) as err:
            raise StoreError(f"cannot open the history database {self.path}: {err}") from None
        self._read_lock = threading.Lock()
        self._reader = self._connect()
        self._lock = threading.Lock()
        self._pending: dict[tuple[CameraId, int], tuple[int, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="history-writer", daemon=True)
        self._last_retention = 0.0
        self.acknowledged = 0
        self.dropped = 0
        self.failures = 0
        self.degraded: str | None = None

    def _connect(self) -> sqlite3.Connection:
        conn = sqlite3.connect(self.path, timeout=5.0, check_same_thread=False, isolation_level=None)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: a commit survives a process kill
        conn.execute("PRAGMA journal_size_limit=4194304")  # the WAL shrinks back to 4 MB after checkpoints
        return conn

    # -- write side ---------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def record(self, snapshot: CountSnapshot) -> None:
        """Queue ``snapshot`` as its camera's row for its second (cheap; called on the detection thread)."""
        key = (snapshot.camera, int(snapshot.timestamp))
        with self._lock:
            self._pending[key] = (snapshot.count, snapshot.smoothed)
            if len(self._pending) > self.max_pending:
                del self._pending[next(iter(self._pending))]
                self.dropped += 1

    @property
    def pending(self) -> int:
        return len(self._pending)

    def flush(self) -> bool:
        """Commit every pending row now; True on success (rows stay pending on failure)."""
        with self._lock:
            batch, self._pending = self._pending, {}
        if not batch:
            return True
        try:
            with self._transaction(self._writer) as cur:
                cur.executemany(
                    "INSERT OR REPLACE INTO counts (camera, ts, count, smoothed) VALUES (?, ?, ?, ?)",
                    [(cam, ts, c, s) for (cam, ts), (c, s) in batch.items()],
                )
        except sqlite3.Error as err:
            with self._lock:  # put the batch back under anything newer
                batch.update(self._pending)
                self._pending = batch
                while len(self._pending) > self.max_pending:
                    del self._pending[next(iter(self._pending))]
                    self.dropped += 1
            self.failures += 1
            self._set_degraded(f"history writes failing: {err}")
            return False
        self.acknowledged += len(batch)
        self._set_degraded(None)
        return True

    def _transaction(self, conn: sqlite3.Connection) -> _Transaction:
        return _Transaction(conn)

    def _set_degraded(self, reason: str | None) -> None:
        if reason == self.degraded:
            return
        if reason:
            log.warning("%s (rows kept pending: %d)", reason, len(self._pending))
        else:
            log.info("history writes recovered")
        self.degraded = reason
        if self.on_degraded is not None:
            self.on_degraded(reason)

    def enforce_retention(self) -> int:
        """Delete rows older than the retention period; returns how many went."""
        cutoff = int(self.clock() - self.retention_s)
        try:
            with self._transaction(self._writer) as cur:
                cur.execute("DELETE FROM counts WHERE ts < ?", (cutoff,))
                removed = cur.rowcount
            self._writer.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        except sqlite3.Error as err:
            log.warning("history retention failed: %s", err)
            return 0
        return max(removed, 0)

    def _run(self) -> None:
        while not self._stop.wait(self.flush_interval_s):
            self.flush()
            now = time.monotonic()
            if now - self._last_retention > RETENTION_CHECK_S:
                self._last_retention = now
                self.enforce_retention()

    def close(self) -> None:
        """Stop the writer, commit what is pending, close the database."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self.flush()
        for conn in (self._writer, self._reader):
            with contextlib.suppress(sqlite3.Error):
                conn.close()

    # -- read side ----------------------------------------------------------------------------
    def query(
        self, camera: CameraId, since: float, until: float, step: float | None = None, limit: int = 10_000
    ) -> list[HistoryPoint]:
        """Rows (``step`` None) or ``step``-second buckets with ``since <= start < until``, oldest first.

        A bucket's ``count`` and ``smoothed`` are means over its rows; ``minimum``/``maximum`` the raw
        count's extremes; ``samples`` the number of rows.
        """
        lo, hi = math.ceil(since), math.ceil(until)
        with self._read_lock:
            if step is None:
                rows = self._reader.execute(
                    "SELECT ts, count, smoothed, count, count, 1 FROM counts"
                    " WHERE camera = ? AND ts >= ? AND ts < ? ORDER BY ts LIMIT ?",
                    (camera, lo, hi, limit),
                ).fetchall()
            else:
                if step <= 0:
                    raise ValueError("step must be positive")
                rows = self._reader.execute(
                    "SELECT CAST((ts - ?) / ? AS INTEGER) AS b, AVG(count), AVG(smoothed), MIN(count),"
                    " MAX(count), COUNT(*) FROM counts WHERE camera = ? AND ts >= ? AND ts < ?"
                    " GROUP BY b ORDER BY b LIMIT ?",
                    (lo, float(step), camera, lo, hi, limit),
                ).fetchall()
                rows = [(lo + b * step, *rest) for b, *rest in rows]
        return [
            HistoryPoint(
                start=float(r[0]),
                count=float(r[1]),
                smoothed=float(r[2]),
                minimum=int(r[3]),
                maximum=int(r[4]),
                samples=int(r[5]),
            )
            for r in rows
        ]

    def row_count(self) -> int:
        with self._read_lock:
            return int(self._reader.execute("SELECT COUNT(*) FROM counts").fetchone()[0])


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on error) on an autocommit connection."""

    def __init__(self, conn: sqlite3.Connection) -> None:
        self.conn = conn

    def __enter__(self) -> sqlite3.Cursor:
        self.cur = self.conn.cursor()
        self.cur.execute("BEGIN IMMEDIATE")
        return self.cur

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            try:
                self.cur.execute("COMMIT")
                return
            except sqlite3.Error:
                with contextlib.suppress(sqlite3.Error):
                    self.conn.execute("ROLLBACK")
                raise
        with contextlib.suppress(sqlite3.Error):
            self.conn.execute("ROLLBACK")
