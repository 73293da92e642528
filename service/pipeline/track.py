"""Per-camera tracking in the pipeline: track ids for the boxes, the tracked count, lines and zones.

``CameraTracking.from_config(camera, width, height)`` builds a ``models.track.Tracker`` with the
camera's ``tracking`` settings and a ``LineCounter`` / ``ZoneCounter`` for each of its ``lines`` and
``zones``; ``step(boxes, scores, timestamp)`` runs one detection pass through them. The counters see
the confirmed tracks of the pass (their filtered centres, original pixels).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from models.track import (
    Crossing,
    FisheyeMotion,
    Line,
    LineCounter,
    Tracker,
    TrackerConfig,
    Zone,
    ZoneCounter,
    ZoneState,
)
from service.config.model import CameraConfig, CircleZone, TrackingConfig

TRAIL_POINTS = 20
"""Centres kept per track for the trail drawn on the video."""


@dataclass(frozen=True)
class TrackStep:
    """What one pass gave: ``track_ids [N]`` per input box (0: no confirmed track), the zones' states,
    the crossings completed in this pass, the lines' ``{id: (in, out)}`` totals, and ``held [K, 5]``:
    the predicted boxes of confirmed tracks missed for at most ``tracking.hold_passes`` passes (they
    still count with ``count: tracks``)."""

    track_ids: np.ndarray
    zones: list[ZoneState]
    crossings: list[Crossing]
    totals: dict[str, tuple[int, int]]
    held: np.ndarray


@dataclass
class CameraTracking:
    """One camera's tracker, line counters, zone counters and trails (the detection thread's alone)."""

    settings: TrackingConfig
    tracker: Tracker
    lines: list[LineCounter]
    zones: list[ZoneCounter]
    trails: dict[int, deque[tuple[float, float]]] = field(default_factory=dict)

    @classmethod
    def from_config(cls, camera: CameraConfig, width: int, height: int) -> CameraTracking:
        """The tracking of ``camera`` for ``width`` x ``height`` original frames."""
        s = camera.tracking
        motion = FisheyeMotion(centre=(width / 2.0, height / 2.0), radius=min(width, height) / 2.0)
        config = TrackerConfig(
            high_score=0.0, low_score=0.0, birth_score=0.0,  # the detector already applied its threshold
            confirm_hits=s.confirm_hits, max_lost=s.max_lost, motion=motion,
        )  # fmt: skip
        lines = [
            LineCounter(Line(c.id, c.points[0], c.points[1], c.in_side), hysteresis=s.line_hysteresis_px)
            for c in camera.lines
        ]
        zones = []
        for z in camera.zones:
            if isinstance(z, CircleZone):
                zone = Zone(z.id, circle=(z.cx, z.cy, z.r))
            else:
                zone = Zone(z.id, polygon=tuple((float(x), float(y)) for x, y in z.points))
            zones.append(ZoneCounter(zone, exit_after_s=s.zone_exit_after_s))
        return cls(s, Tracker(config), lines, zones)

    def restore_totals(self, totals: dict[str, tuple[int, int]]) -> None:
        """Start the lines' in/out totals from stored ones (``{line id: (in, out)}``; others ignored)."""
        for counter in self.lines:
            if counter.line.id in totals:
                counter.total_in, counter.total_out = totals[counter.line.id]

    def step(self, boxes: np.ndarray, scores: np.ndarray, timestamp: float) -> TrackStep:
        """One pass: ``[N, 5]`` boxes and ``[N]`` scores (original pixels), ``timestamp`` in seconds."""
        result = self.tracker.update(boxes, scores)
        ids, xy = result.ids, result.boxes[:, :2]
        crossings = [c for counter in self.lines for c in counter.update(ids, xy, timestamp)]
        zones = [counter.update(ids, xy, timestamp)[0] for counter in self.zones]
        alive = {t.track_id for t in self.tracker.tracks if t.confirmed}
        for tid, (x, y) in zip(ids.tolist(), xy.tolist(), strict=True):
            self.trails.setdefault(tid, deque(maxlen=TRAIL_POINTS)).append((x, y))
        for tid in [k for k in self.trails if k not in alive]:
            del self.trails[tid]
        totals = {c.line.id: (c.total_in, c.total_out) for c in self.lines}
        held = [t.box for t in result.lost if t.lost <= self.settings.hold_passes]
        held_boxes = np.array(held, dtype=np.float32).reshape(-1, 5)
        return TrackStep(result.track_ids, zones, crossings, totals, held_boxes)
