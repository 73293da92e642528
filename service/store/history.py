"""SQLite count history: ``record`` on the frame path is a dict update; a writer thread commits batches.

Table ``counts(camera, ts, count, smoothed)``, primary key ``(camera, ts)``, ``ts`` a whole second
(epoch, UTC). The last snapshot of a second wins. Beside it ``line_totals`` (each counting line's
latest in/out totals) and the event tables of ``service.store.events``: ``zone_visits`` (completed
visits) and ``line_crossings`` (counted crossings), written in the same batches, kept as long as the
counts, and bounded the same way while pending (``max_pending`` events, the oldest dropped first).
A batch is committed every ``flush_interval_s``; a count row is *acknowledged* once its batch is
committed (``acknowledged`` counts them). On SIGKILL at most the rows of the batch not yet
committed are lost (``flush_interval_s`` seconds of counts, visits and crossings). When a write fails
(disk full, read-only) the rows stay pending (bounded: the oldest seconds and events are dropped past
``max_pending`` and counted in ``dropped``), ``on_degraded(reason)`` is called, and the writer retries
each interval; ``on_degraded(None)`` when a write succeeds again.

Small disks: the write-ahead log is checkpointed every ``WAL_AUTOCHECKPOINT_PAGES`` pages (so it is
reused from its start instead of growing), cut back to ``WAL_LIMIT_BYTES`` after each checkpoint,
truncated to zero every ``WAL_TRUNCATE_S`` seconds and after every failed write. A reserve file
(``RESERVE_NAME``, ``RESERVE_BYTES``) is kept in the data dir; when the disk is full it is deleted so
that the store can still checkpoint, delete old rows and go on writing into the space it freed;
``on_degraded`` keeps saying so until the reserve is taken again (the disk has room for it twice).

Opening: by default a database that cannot be opened raises ``StoreError``. With ``open_retry`` (a
function giving the delay before the next try, e.g. ``Backoff.next``) the store starts unopened
instead: ``on_degraded(reason)`` is called, rows are kept pending, ``query`` raises ``StoreError``,
and the writer thread retries until the database opens (then ``on_degraded(None)``).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import os
import sqlite3
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from service.errors import StoreError
from service.store import events
from service.types import CameraId, CountSnapshot, CrossingHistory, HistoryPoint, VisitHistory

log = logging.getLogger(__name__)

DB_NAME = "history.sqlite3"
RESERVE_NAME = "history.reserve"
"""The reserve file in the data dir, given up when the disk is full (see the module docstring)."""
RESERVE_BYTES = 64 * 1024
RETENTION_CHECK_S = 600.0
"""How often old rows are deleted (seconds)."""
WAL_AUTOCHECKPOINT_PAGES = 16
"""A commit that leaves this many pages in the WAL checkpoints it (64 KiB at 4 KiB pages; SQLite's
default, 1000 pages or about 4 MB, is more than a small data dir holds)."""
WAL_LIMIT_BYTES = 64 * 1024
"""``PRAGMA journal_size_limit``: a WAL file longer than this is cut back to it after a checkpoint."""
WAL_TRUNCATE_S = 60.0
"""How often the writer runs ``PRAGMA wal_checkpoint(TRUNCATE)`` (the WAL file back to 0 bytes)."""

SCHEMA = (
    """
CREATE TABLE IF NOT EXISTS counts (
    camera TEXT NOT NULL,
    ts INTEGER NOT NULL,
    count INTEGER NOT NULL,
    smoothed REAL NOT NULL,
    PRIMARY KEY (camera, ts)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS line_totals (
    camera TEXT NOT NULL,
    line TEXT NOT NULL,
    total_in INTEGER NOT NULL,
    total_out INTEGER NOT NULL,
    ts REAL NOT NULL,
    PRIMARY KEY (camera, line)
) WITHOUT ROWID;
"""
    + events.SCHEMA
)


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
        open_retry: Callable[[], float] | None = None,
        reserve_bytes: int = RESERVE_BYTES,
        wal_truncate_s: float = WAL_TRUNCATE_S,
    ) -> None:
        self.path = Path(data_dir) / DB_NAME
        self.reserve_path = Path(data_dir) / RESERVE_NAME
        self.reserve_bytes = reserve_bytes
        self.retention_s = retention_days * 86_400.0
        self.flush_interval_s = flush_interval_s
        self.wal_truncate_s = wal_truncate_s
        self.on_degraded = on_degraded
        self.max_pending = max_pending
        self.clock = clock
        self.open_retry = open_retry
        self._read_lock = threading.Lock()
        self._lock = threading.Lock()
        self._pending: dict[tuple[CameraId, int], tuple[int, float]] = {}
        self._pending_lines: dict[tuple[CameraId, str], tuple[int, int, float]] = {}
        """Each counting line's latest in/out totals (one row per camera and line, replaced)."""
        self._pending_events: deque[events.Event] = deque()
        """Completed zone visits and counted crossings, oldest first (at most ``max_pending``)."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="history-writer", daemon=True)
        self._last_retention = 0.0
        self._last_truncate = time.monotonic()
        self._writer: sqlite3.Connection | None = None
        self._reader: sqlite3.Connection | None = None
        self.acknowledged = 0
        self.dropped = 0
        self.failures = 0
        self.open_attempts = 0
        self.checkpoints = 0
        """``wal_checkpoint(TRUNCATE)`` runs that completed (periodic, after errors, after retention)."""
        self.reserve_releases = 0
        self.reserve_released = False
        """The reserve was given up for a full disk and not taken back yet (health stays degraded)."""
        self.degraded: str | None = None
        self.open_error: str | None = None
        """Why the database is not open (None once it is)."""
        try:
            self._open()
        except StoreError as err:
            if open_retry is None:
                raise
            self.open_error = str(err)
            self._set_degraded(f"{err}; retrying")

    @property
    def opened(self) -> bool:
        """True once the database is open (always, unless ``open_retry`` is set and opening failed)."""
        return self._reader is not None

    def _connect(self) -> sqlite3.Connection:
        conn = sqlite3.connect(self.path, timeout=5.0, check_same_thread=False, isolation_level=None)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: a commit survives a process kill
        conn.execute(f"PRAGMA wal_autocheckpoint={WAL_AUTOCHECKPOINT_PAGES}")  # reuse the WAL, don't grow it
        conn.execute(f"PRAGMA journal_size_limit={WAL_LIMIT_BYTES}")  # and cut it back after checkpoints
        return conn

    def _open(self) -> None:
        """Open both connections and the schema; ``StoreError`` on failure (a full disk: once more
        after giving up the reserve)."""
        self.open_attempts += 1
        try:
            self._open_once()
        except StoreError as err:
            if not self._is_full(err.__cause__) or not self._release_reserve():
                raise
            self._open_once()
        self.open_error = None
        self._take_reserve()

    def _open_once(self) -> None:
        writer: sqlite3.Connection | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            writer = self._connect()
            writer.executescript(SCHEMA)
            reader = self._connect()
        except (OSError, sqlite3.Error) as err:
            if writer is not None:
                with contextlib.suppress(sqlite3.Error):
                    writer.close()
            raise StoreError(f"cannot open the history database {self.path}: {err}") from err
        self._writer = writer
        with self._read_lock:
            self._reader = reader

    # -- the reserve ----------------------------------------------------------------------------
    @staticmethod
    def _is_full(err: BaseException | None) -> bool:
        """Whether ``err`` looks like a full disk (SQLite's FULL or IOERR, or ENOSPC)."""
        if isinstance(err, OSError):
            return err.errno in (errno.ENOSPC, errno.EDQUOT)
        if isinstance(err, sqlite3.Error):
            code = getattr(err, "sqlite_errorcode", 0) & 0xFF
            return code in (sqlite3.SQLITE_FULL, sqlite3.SQLITE_IOERR) or "full" in str(err)
        return False

    def _take_reserve(self) -> bool:
        """Create the reserve file when it is missing and the disk has room for it twice over."""
        if self.reserve_bytes <= 0:
            return False
        if self.reserve_path.exists():
            self.reserve_released = False
            return True
        try:
            fs = os.statvfs(self.reserve_path.parent)
            if fs.f_bavail * fs.f_frsize < 2 * self.reserve_bytes:
                return False
            fd = os.open(self.reserve_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            try:
                try:
                    os.posix_fallocate(fd, 0, self.reserve_bytes)
                except OSError as err:
                    if err.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
                        raise
                    os.write(fd, b"\xa5" * self.reserve_bytes)  # no fallocate here: real blocks
            finally:
                os.close(fd)
        except OSError as err:
            with contextlib.suppress(OSError):
                self.reserve_path.unlink()
            log.debug("history reserve not taken: %s", err)
            return False
        if self.reserve_released:
            self.reserve_released = False
            log.info("disk space is back: history reserve taken again")
        return True

    def _release_reserve(self) -> bool:
        """Delete the reserve file (the disk is full); True when there was one."""
        try:
            self.reserve_path.unlink()
        except OSError:
            return False
        self.reserve_releases += 1
        self.reserve_released = True
        log.warning(
            "disk full: released the %d KiB history reserve so the store can checkpoint and delete",
            self.reserve_bytes // 1024,
        )
        return True

    # -- write side ---------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def record(self, snapshot: CountSnapshot) -> None:
        """Queue ``snapshot`` as its camera's row for its second (cheap; called on the detection thread)."""
        key = (snapshot.camera, int(snapshot.timestamp))
        with self._lock:
            self._pending[key] = (snapshot.count, snapshot.smoothed)
            for line in snapshot.lines:
                self._pending_lines[(snapshot.camera, line.line)] = (
                    line.total_in,
                    line.total_out,
                    snapshot.timestamp,
                )
            if snapshot.zones or snapshot.lines:
                self._pending_events.extend(events.events_of(snapshot))
            if len(self._pending) > self.max_pending:
                del self._pending[next(iter(self._pending))]
                self.dropped += 1
            self._trim_events()

    def _trim_events(self) -> None:
        """Drop the oldest pending events past ``max_pending`` (hold ``_lock``); counted in ``dropped``."""
        while len(self._pending_events) > self.max_pending:
            self._pending_events.popleft()
            self.dropped += 1

    @property
    def pending(self) -> int:
        """Count rows not committed yet."""
        return len(self._pending)

    @property
    def pending_events(self) -> int:
        """Zone visits and line crossings not committed yet."""
        return len(self._pending_events)

    def flush(self) -> bool:
        """Commit every pending row now; True on success (rows stay pending on failure or while the
        database is not open)."""
        writer = self._writer
        if writer is None:
            return False
        with self._lock:
            batch, self._pending = self._pending, {}
            lines, self._pending_lines = self._pending_lines, {}
            pending_events, self._pending_events = self._pending_events, deque()
        if not batch and not lines and not pending_events:
            return True
        try:
            with self._transaction(writer) as cur:
                cur.executemany(
                    "INSERT OR REPLACE INTO counts (camera, ts, count, smoothed) VALUES (?, ?, ?, ?)",
                    [(cam, ts, c, s) for (cam, ts), (c, s) in batch.items()],
                )
                cur.executemany(
                    "INSERT OR REPLACE INTO line_totals (camera, line, total_in, total_out, ts) VALUES (?, ?, ?, ?, ?)",
                    [(cam, line, i, o, ts) for (cam, line), (i, o, ts) in lines.items()],
                )
                events.write(cur, list(pending_events))
        except sqlite3.Error as err:
            with self._lock:  # put the batch back under anything newer
                batch.update(self._pending)
                self._pending = batch
                lines.update(self._pending_lines)
                self._pending_lines = lines
                pending_events.extend(self._pending_events)
                self._pending_events = pending_events
                self._trim_events()
                while len(self._pending) > self.max_pending:
                    del self._pending[next(iter(self._pending))]
                    self.dropped += 1
            self.failures += 1
            self._set_degraded(f"history writes failing: {err}")
            self._after_write_error(err)
            return False
        self.acknowledged += len(batch)
        if self.reserve_released and not self._take_reserve():
            self._set_degraded(
                f"disk full: history is writing into its {self.reserve_bytes // 1024} KiB reserve"
            )
        else:
            self._set_degraded(None)
        return True

    def _after_write_error(self, err: sqlite3.Error) -> None:
        """Make room: on a full disk give up the reserve and delete expired rows; then truncate the WAL."""
        if self._is_full(err) and self._release_reserve():
            self.enforce_retention()  # also truncates the WAL
        else:
            self.checkpoint()

    def checkpoint(self) -> bool:
        """``PRAGMA wal_checkpoint(TRUNCATE)``: copy the WAL into the database and cut it to 0 bytes.

        True when it completed (False while a reader holds an old snapshot, or on an error).
        """
        writer = self._writer
        if writer is None:
            return False
        try:
            busy, _, _ = writer.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()
        except sqlite3.Error as err:
            log.debug("history checkpoint failed: %s", err)
            return False
        if busy:
            return False
        self.checkpoints += 1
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
        """Delete rows older than the retention period (counts, zone visits, line crossings) and
        truncate the WAL; returns how many went."""
        writer = self._writer
        if writer is None:
            return 0
        cutoff = int(self.clock() - self.retention_s)
        try:
            with self._transaction(writer) as cur:
                cur.execute("DELETE FROM counts WHERE ts < ?", (cutoff,))
                removed = max(cur.rowcount, 0) + events.delete_before(cur, cutoff)
        except sqlite3.Error as err:
            log.warning("history retention failed: %s", err)
            self.checkpoint()
            return 0
        self.checkpoint()
        self._last_truncate = time.monotonic()
        return max(removed, 0)

    def _retry_open(self) -> bool:
        """Writer thread, store not open: wait ``open_retry()`` seconds and try; False on ``close()``."""
        assert self.open_retry is not None
        while self._writer is None:
            delay = self.open_retry()
            if self._stop.wait(delay):
                return False
            try:
                self._open()
            except StoreError as err:
                self.open_error = str(err)
                self._set_degraded(f"{err}; retrying")
                log.debug("history store still not open (try %d): %s", self.open_attempts, err)
                continue
            log.info("history store open after %d tries: %s", self.open_attempts, self.path)
            self._set_degraded(None)
        return True

    def _run(self) -> None:
        if self._writer is None and not self._retry_open():
            return
        while not self._stop.wait(self.flush_interval_s):
            self.flush()
            now = time.monotonic()
            if now - self._last_retention > RETENTION_CHECK_S:
                self._last_retention = now
                self.enforce_retention()
            elif now - self._last_truncate > self.wal_truncate_s:
                self._last_truncate = now
                self.checkpoint()

    def close(self) -> None:
        """Stop the writer, commit what is pending, close the database."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        if self._writer is None:
            if self._pending or self._pending_events:
                log.warning(
                    "history store never opened: %d rows and %d events not written",
                    len(self._pending),
                    len(self._pending_events),
                )
            return
        self.flush()
        self.checkpoint()
        with self._read_lock:
            conns = [c for c in (self._writer, self._reader) if c is not None]
            self._writer = self._reader = None
        for conn in conns:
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
            reader = self._require_reader()
            if step is None:
                rows = reader.execute(
                    "SELECT ts, count, smoothed, count, count, 1 FROM counts"
                    " WHERE camera = ? AND ts >= ? AND ts < ? ORDER BY ts LIMIT ?",
                    (camera, lo, hi, limit),
                ).fetchall()
            else:
                if step <= 0:
                    raise ValueError("step must be positive")
                rows = reader.execute(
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

    def line_totals(self) -> dict[CameraId, dict[str, tuple[int, int]]]:
        """The stored in/out totals of every counting line: ``{camera: {line: (in, out)}}`` (as of the
        last flush: the daemon starts its lines from these, so totals survive a restart)."""
        with self._read_lock:
            rows = (
                self._require_reader()
                .execute("SELECT camera, line, total_in, total_out FROM line_totals")
                .fetchall()
            )
        out: dict[CameraId, dict[str, tuple[int, int]]] = {}
        for camera, line, total_in, total_out in rows:
            out.setdefault(camera, {})[line] = (int(total_in), int(total_out))
        return out

    def zone_visits(
        self, camera: CameraId, zone: str, since: float, until: float, limit: int = 10_000
    ) -> VisitHistory:
        """The zone's visits that ended in ``[since, until)`` (epoch seconds): the first ``limit``,
        oldest first, and the count, mean and longest dwell over the whole range."""
        with self._read_lock:
            return events.visits(self._require_reader(), camera, zone, since, until, limit)

    def line_crossings(
        self, camera: CameraId, line: str, since: float, until: float, limit: int = 10_000
    ) -> CrossingHistory:
        """The line's crossings in ``[since, until)`` (epoch seconds): the first ``limit``, oldest
        first, and the in/out totals over the whole range."""
        with self._read_lock:
            return events.crossings(self._require_reader(), camera, line, since, until, limit)

    def row_count(self) -> int:
        with self._read_lock:
            return int(self._require_reader().execute("SELECT COUNT(*) FROM counts").fetchone()[0])

    def _require_reader(self) -> sqlite3.Connection:
        """The read connection (hold ``_read_lock``); ``StoreError`` while the database is not open."""
        if self._reader is None:
            if self.open_error is None:
                raise StoreError("the history database is closed")
            raise StoreError(f"the history database is not open yet: {self.open_error}")
        return self._reader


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
