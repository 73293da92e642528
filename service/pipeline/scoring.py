"""The two score thresholds of a detector in the daemon: the counting one and the tracker's floor.

A detector's ``conf_threshold`` is its counting threshold: boxes scoring at least that are counted,
published, drawn and stored. A tracking camera's tracker runs ``models.track.tracker_thresholds`` of
that threshold, as ``occupancy detect --track`` does (the settings BENCHMARKS.md measured): its
second association stage takes boxes down to a third of it (``low_score``). So when a camera that
tracks runs a detector, the worker runs a shallow copy of it (same weights, same backend) whose
output floor is that low score, and splits each pass's boxes by the counting threshold
(``service.pipeline.detect``); the detector object given is left as it is. A detector whose threshold
cannot be set (the teacher's is fixed) runs as it is and its tracker has no low-score stage, as in
``detect --track``.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from models.track import tracker_thresholds


class BatchDetector(Protocol):
    """What the pipeline needs of ``models.Detector`` (or ``models.teacher.FisheyeTeacher``).

    ``detect_batch(frames)`` takes ``[H, W, 3]`` uint8 BGR frames (sizes may differ) and returns one
    result per frame with ``.boxes`` ``[N, 5]`` ``[cx, cy, w, h, deg]`` in that frame's pixels and
    ``.scores`` ``[N]``, after ONMS at the detector's ``conf_threshold`` (its counting threshold, in
    ``[0, 1]``; the worker may run a copy with a lower one, see :func:`scoring_for`).
    """

    @property
    def conf_threshold(self) -> float: ...

    def detect_batch(self, frames: list[np.ndarray]) -> Sequence[Any]: ...


@dataclass(frozen=True, slots=True)
class Scoring:
    """One detector as the worker runs it, and the thresholds its boxes are split by.

    Attributes:
        detector: what runs: the detector given, or (``lowered``) a shallow copy of it whose
            ``conf_threshold`` is ``tracker_thresholds(count_threshold)["low_score"]``.
        count_threshold: the given detector's ``conf_threshold``, read once when it was given: boxes
            scoring at least this are counted, published, drawn and stored; the others only go
            to the tracker.
        low_stage: whether the tracker's low-score stage runs (``False``: the detector's floor could
            not be lowered, so its ``low_score`` is its ``high_score``, as in ``detect --track``).
        lowered: whether ``detector`` is the lowered copy.
    """

    detector: BatchDetector
    count_threshold: float
    low_stage: bool = True
    lowered: bool = False


def tracking_scores(count_threshold: float, *, low_stage: bool = True) -> dict[str, float]:
    """The tracker's score settings (``TrackerConfig`` fields) for a counting threshold in ``[0, 1]``:
    ``tracker_thresholds``, with ``low_score`` raised to ``high_score`` without the low-score stage."""
    scores = tracker_thresholds(count_threshold)
    if not low_stage:
        scores["low_score"] = scores["high_score"]
    return scores


def scoring_for(detector: BatchDetector, *, tracking: bool) -> Scoring:
    """How the worker runs ``detector``: as it is when no camera of it tracks (``tracking`` False),
    else with its output floor at the tracker's low score (a shallow copy; ``detector`` is unchanged)."""
    count = float(detector.conf_threshold)
    if not tracking:
        return Scoring(detector, count)
    floor = tracking_scores(count)["low_score"]
    if floor >= count:  # it keeps every box the tracker takes already (and the count must not change)
        return Scoring(detector, count)
    lowered = copy.copy(detector)
    try:
        lowered.conf_threshold = floor  # type: ignore[misc]
    except AttributeError:  # the teacher's threshold is fixed: no low-score stage
        return Scoring(detector, count, low_stage=False)
    return Scoring(lowered, count, lowered=True)
