"""The teacher as the auto lifecycle runs it: one pass at its floor serves both counting and auditing.

``FloorTeacher`` wraps a ``FisheyeTeacher`` loaded with its output floor at ``floor`` (the score under
which ``occupancy adapt`` drops its boxes): the teacher worker audits with every box of that pass (those
under the counting threshold are the agreement's ignored boxes), and counts with the boxes at or over
``conf_threshold``, which, unlike the teacher's own, can be lowered (``service.pipeline.scoring``): a
tracking camera's tracker then gets the boxes between the floor and the counting threshold too.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from models.detector import Detections

TEACHER_WORK_SIDE = 2048
"""Longest side, in pixels, of the working frames a daemon that runs the teacher decodes to (a bigger
frame is scaled down to it; the video is still encoded at ``video.max_side``). The teacher cuts its
windows from the fisheye disc and scales each to its 416 px input: on a disc of under about 420 px
radius it upsamples, and misses and doubles people. Measured on the office frames 6, 10 and 14 (8, 8
and 7 people): 8, 7 and 6 found at 1920 px, 12, 5 and 6 at 1024 px."""


class FloorTeacher:
    """``teacher`` (its floor at ``floor``) seen through a counting threshold ``conf_threshold``."""

    def __init__(self, teacher: Any, conf_threshold: float, floor: float) -> None:
        self.teacher, self.conf_threshold, self.floor = teacher, conf_threshold, floor

    def detect_all(self, frames: list[np.ndarray]) -> list[Detections]:
        """Every box down to the floor, per ``[H, W, 3]`` uint8 BGR frame."""
        return list(self.teacher.detect_batch(frames))

    def detect_batch(self, frames: list[np.ndarray]) -> list[Detections]:
        """The boxes at or over ``conf_threshold`` (all of them when it is at or under the floor)."""
        results = self.detect_all(frames)
        if self.conf_threshold <= self.floor:
            return results
        out = []
        for r in results:
            keep = r.scores >= self.conf_threshold
            out.append(r if keep.all() else Detections(r.boxes[keep], r.scores[keep]))
        return out

    def detect(self, frame_bgr: np.ndarray) -> Detections:
        return self.detect_batch([frame_bgr])[0]
