"""Per-camera tracking in the pipeline: track ids for the boxes, the tracked count, lines and zones.

``CameraTracking.from_config(camera, width, height, count_threshold)`` builds a
``models.track.Tracker`` with the score settings ``occupancy detect --track`` runs
(``models.track.tracker_thresholds`` of the detector's counting threshold, the ones BENCHMARKS.md
measured), the camera's ``tracking`` settings (``confirm_hits``, ``max_lost``; with ``appearance`` the detection worker hands ``step`` each
box's colour descriptor) and a ``LineCounter`` / ``ZoneCounter`` for each of its ``lines`` and
``zones``; ``step(boxes, scores, timestamp)`` runs one detection pass through them. The counters see
the confirmed tracks of the pass (their filtered centres, original pixels). The zone visits that end
in a pass are handed on in its ``TrackStep`` (for the history store) and not kept here.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from models.track import (
    Crossing,
    Line,
    LineCounter,
    Tracker,
    TrackerConfig,
    Visit,
    Zone,
    ZoneCounter,
    ZoneState,
)
from service.config.model import CameraConfig, CircleZone, TrackingConfig
from service.pipeline.scoring import tracking_scores

TRAIL_POINTS = 20
"""Centres kept per track for the trail drawn on the video."""


@dataclass(frozen=True)
class TrackStep:
    """What one pass gave: ``track_ids [N]`` per input box (0: no confirmed track), the zones' states,
    the crossings completed in this pass, the lines' ``{id: (in, out)}`` totals, ``held [K, 5]``:
    the predicted boxes of confirmed tracks missed for at most ``tracking.hold_passes`` passes (they
    still count with ``count: tracks``), and the zone visits that ended in this pass (times in the
    passes' seconds)."""

    track_ids: np.ndarray
    zones: list[ZoneState]
    crossings: list[Crossing]
    totals: dict[str, tuple[int, int]]
    held: np.ndarray
    visits: list[Visit] = field(default_factory=list)


@dataclass
class CameraTracking:
    """One camera's tracker, line counters, zone counters and trails (the detection thread's alone).

    ``scores``: the ``(counting threshold, low-score stage)`` its tracker's score settings are for.
    """

    settings: TrackingConfig
    tracker: Tracker
    lines: list[LineCounter]
    zones: list[ZoneCounter]
    trails: dict[int, deque[tuple[float, float]]] = field(default_factory=dict)
    scores: tuple[float, bool] = (0.0, True)

    @classmethod
    def from_config(
        cls, camera: CameraConfig, width: int, height: int, count_threshold: float, *, low_stage: bool = True
    ) -> CameraTracking:
        """The tracking of ``camera`` for ``width`` x ``height`` original frames (pixels) from a detector
        counting at ``count_threshold`` (``[0, 1]``) whose boxes reach down to the tracker's low score
        (``low_stage``; False: the detector's floor is fixed and the low-score stage is off)."""
        s = camera.tracking
        config = TrackerConfig.for_image(
            width, height, **tracking_scores(count_threshold, low_stage=low_stage),
            confirm_hits=s.confirm_hits, max_lost=s.max_lost,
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
        return cls(s, Tracker(config), lines, zones, scores=(count_threshold, low_stage))

    def rescore(self, count_threshold: float, *, low_stage: bool = True) -> None:
        """Take the score settings of a new counting threshold (a detector swap); the tracks stay."""
        scores = tracking_scores(count_threshold, low_stage=low_stage)
        self.tracker.config = dataclasses.replace(self.tracker.config, **scores)  # type: ignore[arg-type]
        self.scores = (count_threshold, low_stage)

    def restore_totals(self, totals: dict[str, tuple[int, int]]) -> None:
        """Start the lines' in/out totals from stored ones (``{line id: (in, out)}``; others ignored)."""
        for counter in self.lines:
            if counter.line.id in totals:
                counter.total_in, counter.total_out = totals[counter.line.id]

    def end_visits(self) -> list[Visit]:
        """End every zone visit still open (the daemon stops): each at the time its person was last
        seen inside, as if they had been gone ``tracking.zone_exit_after_s``."""
        ended: list[Visit] = []
        nobody, nowhere = np.zeros(0, dtype=np.int64), np.zeros((0, 2), dtype=np.float64)
        for counter in self.zones:
            ended.extend(counter.update(nobody, nowhere, math.inf)[1])
            counter.visits.clear()
        return ended

    def step(
        self, boxes: np.ndarray, scores: np.ndarray, timestamp: float, descriptors: np.ndarray | None = None
    ) -> TrackStep:
        """One pass: ``[N, 5]`` boxes and ``[N]`` scores (original pixels), ``timestamp`` in seconds,
        ``descriptors``: the boxes' ``[N, D]`` colour descriptors (``models.track.box_colours``) or None."""
        result = self.tracker.update(boxes, scores, descriptors)
        ids, xy = result.ids, result.boxes[:, :2]
        crossings = [c for counter in self.lines for c in counter.update(ids, xy, timestamp)]
        zones: list[ZoneState] = []
        visits: list[Visit] = []
        for counter in self.zones:
            state, ended = counter.update(ids, xy, timestamp)
            zones.append(state)
            visits.extend(ended)
            counter.visits.clear()  # the counter keeps every visit; the daemon hands them on instead
        alive = {t.track_id for t in self.tracker.tracks if t.confirmed}
        for tid, (x, y) in zip(ids.tolist(), xy.tolist(), strict=True):
            self.trails.setdefault(tid, deque(maxlen=TRAIL_POINTS)).append((x, y))
        for tid in [k for k in self.trails if k not in alive]:
            del self.trails[tid]
        totals = {c.line.id: (c.total_in, c.total_out) for c in self.lines}
        held = [t.box for t in result.lost if t.lost <= self.settings.hold_passes]
        held_boxes = np.array(held, dtype=np.float32).reshape(-1, 5)
        return TrackStep(result.track_ids, zones, crossings, totals, held_boxes, visits)
