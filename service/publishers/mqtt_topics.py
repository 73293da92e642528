"""The daemon's MQTT topics and their payloads (pure functions; docs/MQTT.md is the reference).

Topics under ``base`` (``mqtt.base_topic``, default ``occupancy``), all QoS 1:

- ``{base}/status``: ``online`` / ``offline`` (retained; the last will is ``offline``).
- ``{base}/{camera}/count``: the published count, a plain integer (retained; empty before the first).
- ``{base}/{camera}/state``: ``{"v", "camera", "count", "raw", "timestamp", "state", "counting"}``
  (retained); ``count`` the published (smoothed, rounded) count, ``raw`` the latest pass's,
  ``state`` the camera's source state, ``counting`` the object of the HTTP API
  (:meth:`service.types.CountingStatus.to_json`).
- ``{base}/{camera}/zones/{zone}/count``: the people in the zone, an integer (retained).
- ``{base}/{camera}/lines/{line}``: ``{"in", "out"}`` totals (retained).
- ``{base}/{camera}/lines/{line}/crossing``: one ``{"v", "camera", "line", "track_id", "direction",
  "timestamp"}`` per crossing (not retained).
- ``{base}/{camera}/zones/{zone}/visit``: one ``{"v", "camera", "zone", "track_id", "entered_at",
  "left_at", "dwell_s"}`` per completed visit (not retained).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass

from service.types import (
    SCHEMA_VERSION,
    CameraId,
    CameraInfo,
    CameraStatus,
    CountingStatus,
    CountSnapshot,
    HistoryReader,
    iso_utc,
    people_count,
)

RESTORE_MAX_AGE_S = 600.0
"""On start, a camera's last stored count at most this old sets its count and state topics (older:
the count topic is cleared until the first pass)."""
QOS = 1
"""Every message is sent at QoS 1 (at least once)."""
ONLINE, OFFLINE = b"online", b"offline"


@dataclass(frozen=True, slots=True)
class Message:
    """One MQTT message to send: an empty ``payload`` on a retained topic clears it."""

    topic: str
    payload: bytes
    retain: bool


def _json(doc: Mapping[str, object]) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()


class Topics:
    """The topic names under one base topic."""

    def __init__(self, base: str) -> None:
        self.base = base

    @property
    def status(self) -> str:
        return f"{self.base}/status"

    def camera(self, camera: CameraId) -> str:
        return f"{self.base}/{camera}"

    def count(self, camera: CameraId) -> str:
        return f"{self.base}/{camera}/count"

    def state(self, camera: CameraId) -> str:
        return f"{self.base}/{camera}/state"

    def zone_count(self, camera: CameraId, zone: str) -> str:
        return f"{self.base}/{camera}/zones/{zone}/count"

    def zone_visit(self, camera: CameraId, zone: str) -> str:
        return f"{self.base}/{camera}/zones/{zone}/visit"

    def line(self, camera: CameraId, line: str) -> str:
        return f"{self.base}/{camera}/lines/{line}"

    def line_crossing(self, camera: CameraId, line: str) -> str:
        return f"{self.base}/{camera}/lines/{line}/crossing"


def state_doc(
    camera: CameraId,
    snapshot: CountSnapshot | None,
    status: CameraStatus | None,
    counting: CountingStatus | None,
) -> dict[str, object]:
    """The ``state`` document; ``count``, ``raw`` and ``timestamp`` are null before the first count."""
    return {
        "v": SCHEMA_VERSION,
        "camera": camera,
        "count": people_count(snapshot.smoothed) if snapshot is not None else None,
        "raw": snapshot.count if snapshot is not None else None,
        "timestamp": iso_utc(snapshot.timestamp) if snapshot is not None else None,
        "state": status.state.value if status is not None else "starting",
        "counting": counting.to_json() if counting is not None else None,
    }


def camera_messages(
    topics: Topics,
    info: CameraInfo,
    snapshot: CountSnapshot | None,
    status: CameraStatus | None,
    counting: CountingStatus | None,
    line_totals: Mapping[str, tuple[int, int]] | None = None,
) -> list[Message]:
    """Every retained topic of one camera, set from ``snapshot`` (its latest pass, or one restored
    from the history). Without a snapshot the count topic is cleared (no stale number). A configured
    zone the snapshot does not carry counts 0 (nobody tracked yet); a configured line the snapshot
    does not carry has its ``line_totals`` (restored from the history), else 0 and 0."""
    camera = info.id
    count = b"" if snapshot is None else str(people_count(snapshot.smoothed)).encode()
    out = [
        Message(topics.count(camera), count, True),
        Message(topics.state(camera), _json(state_doc(camera, snapshot, status, counting)), True),
    ]
    zones = {z.zone: z.count for z in snapshot.zones} if snapshot is not None else {}
    for zone in info.zones:
        out.append(Message(topics.zone_count(camera, zone), str(zones.get(zone, 0)).encode(), True))
    lines = {f.line: (f.total_in, f.total_out) for f in snapshot.lines} if snapshot is not None else {}
    for line in info.lines:
        n_in, n_out = lines.get(line) or (line_totals or {}).get(line, (0, 0))
        out.append(Message(topics.line(camera, line), _json({"in": n_in, "out": n_out}), True))
    return out


def event_messages(topics: Topics, snapshot: CountSnapshot) -> list[Message]:
    """The pass's events: one message per line crossing and one per completed zone visit."""
    camera = snapshot.camera
    out = []
    for figure in snapshot.lines:
        times = figure.crossed_at or (snapshot.timestamp,) * len(figure.crossings)
        for (track_id, direction), when in zip(figure.crossings, times, strict=False):
            doc = {"v": SCHEMA_VERSION, "camera": camera, "line": figure.line, "track_id": track_id,
                   "direction": "in" if direction == "in" else "out", "timestamp": iso_utc(when)}  # fmt: skip
            out.append(Message(topics.line_crossing(camera, figure.line), _json(doc), False))
    for zone in snapshot.zones:
        for track_id, entered, left in zone.visits:
            doc = {"v": SCHEMA_VERSION, "camera": camera, "zone": zone.zone, "track_id": track_id,
                   "entered_at": iso_utc(entered), "left_at": iso_utc(left),
                   "dwell_s": round(left - entered, 3)}  # fmt: skip
            out.append(Message(topics.zone_visit(camera, zone.zone), _json(doc), False))
    return out


def has_events(snapshot: CountSnapshot) -> bool:
    """Whether the pass carries a crossing or a completed visit (cheap: the pipeline's thread asks)."""
    return any(f.crossings for f in snapshot.lines) or any(z.visits for z in snapshot.zones)


def restored_snapshot(history: HistoryReader | None, camera: CameraId, now: float) -> CountSnapshot | None:
    """The camera's last count in the history at most ``RESTORE_MAX_AGE_S`` old, as a snapshot
    (``frame`` -1, no zones or lines); None without one, or when the history cannot be read."""
    if history is None:
        return None
    try:
        points = history.query(camera, now - RESTORE_MAX_AGE_S, now + 1.0)
    except Exception:  # not open yet, or failing: nothing restored (health says why)
        return None
    if not points:
        return None
    last = points[-1]
    return CountSnapshot(camera, round(last.count), last.smoothed, last.start, frame=-1)
