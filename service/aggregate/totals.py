"""The arithmetic of the aggregator: each camera's latest count, its age, and group totals.

Staleness uses the aggregator's own monotonic clock: a camera's age is the time since a count with
a new ``(timestamp, frame)`` arrived (a daemon's periodic re-publication of an unchanged count does
not make a dead camera look alive, and clocks of different boxes need not agree).

Overlaps: a person seen by two cameras must be counted once. The daemon counts by region of
interest, so the right fix is on the daemons: draw the ROIs so that each area of the floor belongs
to exactly one camera; the counts are then disjoint and the group total is their sum (declare such
a set ``combine: roi``, or leave it out). Where the shared area is not excluded by an ROI, declare
the cameras ``combine: max``: the set contributes the largest of its fresh members' counts (exact
when the views coincide, a lower bound when they only partly overlap). Every camera not in an
overlap set is added as is. Stale cameras contribute nothing, and the document lists them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from datetime import datetime

from service.aggregate.config import Group
from service.types import SCHEMA_VERSION, CameraId, iso_utc


@dataclass(frozen=True, slots=True)
class Reading:
    """A camera's latest count as received; ``received`` is the aggregator's ``time.monotonic()``."""

    camera: CameraId
    count: int
    smoothed: float
    timestamp: str
    frame: int
    received: float


def parse_count(doc: object) -> tuple[CameraId, int, float, str, int]:
    """A daemon's count document -> ``(camera, count, smoothed, timestamp, frame)``; ``ValueError`` if bad."""
    if not isinstance(doc, dict) or doc.get("v") != SCHEMA_VERSION:
        raise ValueError("not a version-1 count document")
    camera, count, frame = doc.get("camera"), doc.get("count"), doc.get("frame")
    smoothed, timestamp = doc.get("smoothed", count), doc.get("timestamp")
    if not isinstance(camera, str) or not isinstance(count, int) or isinstance(count, bool) or count < 0:
        raise ValueError("camera or count missing or malformed")
    if not isinstance(frame, int) or not isinstance(timestamp, str):
        raise ValueError("frame or timestamp missing or malformed")
    if not isinstance(smoothed, int | float) or not math.isfinite(float(smoothed)):
        raise ValueError("smoothed is not a number")
    datetime.fromisoformat(timestamp.replace("Z", "+00:00"))
    return camera, count, float(smoothed), timestamp, frame


class Latest:
    """The latest reading per camera (not thread-safe: the aggregator holds its lock)."""

    def __init__(self) -> None:
        self.readings: dict[CameraId, Reading] = {}

    def update(self, doc: object, now: float | None = None) -> bool:
        """Take a count document; True if it is new (not a repeat of the reading held)."""
        camera, count, smoothed, timestamp, frame = parse_count(doc)
        held = self.readings.get(camera)
        if held is not None and (held.timestamp, held.frame) == (timestamp, frame):
            return False
        received = time.monotonic() if now is None else now
        self.readings[camera] = Reading(camera, count, smoothed, timestamp, frame, received)
        return True


def group_total(
    name: str, group: Group, readings: dict[CameraId, Reading], *, now: float, stale_after_s: float
) -> dict[str, object]:
    """The group's total document (see the module docstring for how counts are combined).

    ``{"v", "group", "total", "smoothed_total", "complete", "timestamp", "stale_after_s",
    "fresh": [ids], "stale": [ids, never-seen included], "cameras": [{"camera", "count", "smoothed",
    "frame", "timestamp", "age_s", "stale"}], "overlaps": [{"cameras", "combine", "count"}]}``
    """
    cameras: list[dict[str, object]] = []
    fresh: dict[CameraId, Reading] = {}
    for cam in group.cameras:
        reading = readings.get(cam)
        age = None if reading is None else max(0.0, now - reading.received)
        stale = age is None or age > stale_after_s
        if reading is not None and not stale:
            fresh[cam] = reading
        cameras.append(
            {
                "camera": cam,
                "count": None if reading is None else reading.count,
                "smoothed": None if reading is None else reading.smoothed,
                "frame": None if reading is None else reading.frame,
                "timestamp": None if reading is None else reading.timestamp,
                "age_s": None if age is None else round(age, 3),
                "stale": stale,
            }
        )
    in_overlap = {cam for overlap in group.overlaps for cam in overlap.cameras}
    total = sum(r.count for cam, r in fresh.items() if cam not in in_overlap)
    smoothed_total = sum(r.smoothed for cam, r in fresh.items() if cam not in in_overlap)
    overlaps: list[dict[str, object]] = []
    for overlap in group.overlaps:
        members = [fresh[cam] for cam in overlap.cameras if cam in fresh]
        if overlap.combine == "max":
            count = max((r.count for r in members), default=0)
            smoothed = max((r.smoothed for r in members), default=0.0)
        else:
            count = sum(r.count for r in members)
            smoothed = sum(r.smoothed for r in members)
        total += count
        smoothed_total += smoothed
        overlaps.append({"cameras": list(overlap.cameras), "combine": overlap.combine, "count": count})
    stale_ids = [c["camera"] for c in cameras if c["stale"]]
    return {
        "v": SCHEMA_VERSION,
        "group": name,
        "total": total,
        "smoothed_total": round(smoothed_total, 3),
        "complete": not stale_ids,
        "timestamp": iso_utc(time.time()),
        "stale_after_s": stale_after_s,
        "fresh": [cam for cam in group.cameras if cam in fresh],
        "stale": stale_ids,
        "cameras": cameras,
        "overlaps": overlaps,
    }


def change_key(doc: dict[str, object]) -> tuple[object, ...]:
    """What makes a total worth publishing at once: the totals, the stale set, every camera's count."""
    cams = doc["cameras"]
    assert isinstance(cams, list)
    return (
        doc["total"],
        doc["smoothed_total"],
        tuple(doc["stale"]),  # type: ignore[arg-type]
        tuple((c["camera"], c["count"]) for c in cams),
    )
