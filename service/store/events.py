"""Zone visits and line crossings in the history database: the tables, their writes and reads.

``HistoryStore`` owns the connections, the batching and the retries; this module holds the SQL of
the two event tables (times are epoch seconds, UTC, as floats):

- ``zone_visits(camera, zone, track_id, entered_at, left_at)``: one row per completed visit (the
  person was seen outside the zone, or not seen for ``tracking.zone_exit_after_s``, or the daemon
  stopped); a visit belongs to the time range that holds its ``left_at``.
- ``line_crossings(camera, line, track_id, direction, ts)``: one row per counted crossing,
  ``direction`` ``'in'`` or ``'out'``, ``ts`` the time of the detection pass that saw it cross.

Retention deletes both by that time, as it deletes counts.

The documents of a range read (``zone_history_document``, ``line_history_document``) are built here
once: ``GET /api/v1/cameras/{id}/zones/{zone}/history`` and ``.../lines/{line}/history`` send them,
and so do the Zenoh queryables ``{prefix}/{camera}/zones/{zone}/history`` and
``{prefix}/{camera}/lines/{line}/history``.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass

from service.types import (
    SCHEMA_VERSION,
    CameraId,
    CountSnapshot,
    CrossingHistory,
    LineCrossing,
    VisitHistory,
    ZoneVisit,
    iso_utc,
)

SCHEMA = """
CREATE TABLE IF NOT EXISTS zone_visits (
    camera TEXT NOT NULL,
    zone TEXT NOT NULL,
    left_at REAL NOT NULL,
    track_id INTEGER NOT NULL,
    entered_at REAL NOT NULL,
    PRIMARY KEY (camera, zone, left_at, track_id)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS line_crossings (
    camera TEXT NOT NULL,
    line TEXT NOT NULL,
    ts REAL NOT NULL,
    track_id INTEGER NOT NULL,
    direction TEXT NOT NULL CHECK (direction IN ('in', 'out')),
    PRIMARY KEY (camera, line, ts, track_id)
) WITHOUT ROWID;
"""


@dataclass(frozen=True, slots=True)
class VisitRow:
    """A visit waiting to be written (epoch seconds)."""

    camera: CameraId
    zone: str
    track_id: int
    entered_at: float
    left_at: float


@dataclass(frozen=True, slots=True)
class CrossingRow:
    """A crossing waiting to be written (``ts`` in epoch seconds)."""

    camera: CameraId
    line: str
    track_id: int
    direction: str
    ts: float


Event = VisitRow | CrossingRow


def events_of(snapshot: CountSnapshot) -> list[Event]:
    """The visits that ended and the crossings counted in one detection pass (often none)."""
    out: list[Event] = []
    for zone in snapshot.zones:
        for track_id, entered, left in zone.visits:
            out.append(VisitRow(snapshot.camera, zone.zone, track_id, entered, left))
    for line in snapshot.lines:
        times = line.crossed_at if len(line.crossed_at) == len(line.crossings) else ()
        for k, (track_id, direction) in enumerate(line.crossings):
            ts = times[k] if times else snapshot.timestamp
            out.append(CrossingRow(snapshot.camera, line.line, track_id, direction, ts))
    return out


def write(cur: sqlite3.Cursor, events: list[Event]) -> None:
    """Insert ``events`` inside the caller's transaction (a row written twice stays one row)."""
    cur.executemany(
        "INSERT OR REPLACE INTO zone_visits (camera, zone, left_at, track_id, entered_at) VALUES (?, ?, ?, ?, ?)",
        [(e.camera, e.zone, e.left_at, e.track_id, e.entered_at) for e in events if isinstance(e, VisitRow)],
    )
    cur.executemany(
        "INSERT OR REPLACE INTO line_crossings (camera, line, ts, track_id, direction) VALUES (?, ?, ?, ?, ?)",
        [(e.camera, e.line, e.ts, e.track_id, e.direction) for e in events if isinstance(e, CrossingRow)],
    )


def delete_before(cur: sqlite3.Cursor, cutoff: float) -> int:
    """Delete the visits that ended and the crossings counted before ``cutoff`` (epoch seconds)."""
    cur.execute("DELETE FROM zone_visits WHERE left_at < ?", (cutoff,))
    removed = max(cur.rowcount, 0)
    cur.execute("DELETE FROM line_crossings WHERE ts < ?", (cutoff,))
    return removed + max(cur.rowcount, 0)


def visits(
    conn: sqlite3.Connection, camera: CameraId, zone: str, since: float, until: float, limit: int
) -> VisitHistory:
    """The zone's visits with ``since <= left_at < until``: the first ``limit``, oldest first, and the
    count, mean and longest dwell (seconds) over all of them."""
    where = "WHERE camera = ? AND zone = ? AND left_at >= ? AND left_at < ?"
    args = (camera, zone, since, until)
    rows = conn.execute(
        f"SELECT track_id, entered_at, left_at FROM zone_visits {where} ORDER BY left_at, track_id LIMIT ?",
        (*args, limit),
    ).fetchall()
    n, mean, longest = conn.execute(
        f"SELECT COUNT(*), AVG(left_at - entered_at), MAX(left_at - entered_at) FROM zone_visits {where}",
        args,
    ).fetchone()
    return VisitHistory(
        rows=tuple(ZoneVisit(int(t), float(a), float(b)) for t, a, b in rows),
        visits=int(n),
        mean_dwell_s=float(mean or 0.0),
        max_dwell_s=float(longest or 0.0),
    )


def crossings(
    conn: sqlite3.Connection, camera: CameraId, line: str, since: float, until: float, limit: int
) -> CrossingHistory:
    """The line's crossings with ``since <= ts < until``: the first ``limit``, oldest first, and the
    in/out totals over all of them."""
    where = "WHERE camera = ? AND line = ? AND ts >= ? AND ts < ?"
    args = (camera, line, since, until)
    rows = conn.execute(
        f"SELECT track_id, direction, ts FROM line_crossings {where} ORDER BY ts, track_id LIMIT ?",
        (*args, limit),
    ).fetchall()
    totals = dict(
        conn.execute(
            f"SELECT direction, COUNT(*) FROM line_crossings {where} GROUP BY direction", args
        ).fetchall()
    )
    return CrossingHistory(
        rows=tuple(LineCrossing(int(t), str(d), float(ts)) for t, d, ts in rows),
        total_in=int(totals.get("in", 0)),
        total_out=int(totals.get("out", 0)),
    )


def zone_history_document(
    camera: CameraId, zone: str, since: float, until: float, found: VisitHistory
) -> dict[str, object]:
    """A zone's visits in ``[since, until)`` as JSON: ``{"v", "camera", "since", "until", "truncated",
    "zone", "summary": {"visits", "mean_dwell_s", "max_dwell_s"}, "visits": [{"track_id",
    "entered_at", "left_at", "dwell_s"}]}`` (times ISO 8601 UTC, seconds rounded to 1 ms)."""
    return {
        "v": SCHEMA_VERSION,
        "camera": camera,
        "since": iso_utc(since),
        "until": iso_utc(until),
        "truncated": found.visits > len(found.rows),
        "zone": zone,
        "summary": {
            "visits": found.visits,
            "mean_dwell_s": round(found.mean_dwell_s, 3),
            "max_dwell_s": round(found.max_dwell_s, 3),
        },
        "visits": [
            {
                "track_id": v.track_id,
                "entered_at": iso_utc(v.entered_at),
                "left_at": iso_utc(v.left_at),
                "dwell_s": round(v.dwell_s, 3),
            }
            for v in found.rows
        ],
    }


def line_history_document(
    camera: CameraId, line: str, since: float, until: float, found: CrossingHistory
) -> dict[str, object]:
    """A line's crossings in ``[since, until)`` as JSON: ``{"v", "camera", "since", "until",
    "truncated", "line", "summary": {"in", "out"}, "crossings": [{"track_id", "direction",
    "timestamp"}]}`` (times ISO 8601 UTC; ``direction`` ``"in"`` or ``"out"``)."""
    return {
        "v": SCHEMA_VERSION,
        "camera": camera,
        "since": iso_utc(since),
        "until": iso_utc(until),
        "truncated": found.total_in + found.total_out > len(found.rows),
        "line": line,
        "summary": {"in": found.total_in, "out": found.total_out},
        "crossings": [
            {
                "track_id": c.track_id,
                "direction": "in" if c.direction == "in" else "out",
                "timestamp": iso_utc(c.timestamp),
            }
            for c in found.rows
        ],
    }
