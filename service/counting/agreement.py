"""SARM against the teacher on a camera's own frames: the audit's agreement and when to abstain.

An audited frame is the two detectors' boxes on the same image (``AuditFrame``). Over a window of
them, ``window_agreement`` scores SARM with the CEPDOF protocol, the teacher's boxes as the truth:
those at or over the teacher's counting threshold are people, those between its floor and that
threshold are ignored (neither a miss nor a false box), exactly as ``occupancy adapt`` labels the
held-back frames whose agreement proves a camera. The count error is the mean absolute difference of
the two counts per frame, each at its own counting threshold; a SARM box on one the teacher was unsure
of counts on neither side (``models.eval.evaluate``), so the teacher's doubt is not held against SARM
either way (on the office camera the teacher is unsure of 3-9 boxes a frame).

The teacher is not always the better detector: on real frames made dark and noisy the plain teacher
fell from AP50 0.96 to 0.48 while an adapted SARM kept 0.66 (issue 27's camera). Its low-light input
(``models.teacher.lowlight``) keeps it at 0.82-0.85 on the darkened office and sparse rooms, still
under its lit 0.88-0.90, so an audit stays on the safe side and abstains on frames where the teacher
is unreliable (``teacher_unreliable``): too dark (90th-percentile grey level of a small
grey copy under ``min_brightness``; measured: real frames 147-169, the same frames darkened 32-37) or
too noisy (median absolute Laplacian over ``max_noise`` grey levels; measured: 0-2 normal, 6-8 dark).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from models.data.formats import Dataset, DetectionRecord, GroundTruth, ImageRecord
from models.eval import evaluate
from models.teacher.lowlight import brightness
from service.types import Agreement


@dataclass(frozen=True, slots=True)
class AuditFrame:
    """Both detectors on one frame: boxes ``[N, 5]`` / ``[M, 5]`` ``[cx, cy, w, h, deg]`` in the same
    pixels, scores ``[N]`` / ``[M]``; ``at`` is when it was audited (epoch seconds)."""

    sarm_boxes: np.ndarray
    sarm_scores: np.ndarray
    teacher_boxes: np.ndarray
    teacher_scores: np.ndarray
    at: float = 0.0

    def to_json(self) -> dict[str, object]:
        return {
            "at": self.at,
            "sarm": [
                [*map(_round, b), _round(s)] for b, s in zip(self.sarm_boxes, self.sarm_scores, strict=True)
            ],
            "teacher": [
                [*map(_round, b), _round(s)]
                for b, s in zip(self.teacher_boxes, self.teacher_scores, strict=True)
            ],
        }

    @staticmethod
    def from_json(doc: dict[str, object]) -> AuditFrame:
        def split(rows: object) -> tuple[np.ndarray, np.ndarray]:
            array = np.asarray(rows if isinstance(rows, list) else [], dtype=np.float32).reshape(-1, 6)
            return array[:, :5].copy(), array[:, 5].copy()

        sarm_boxes, sarm_scores = split(doc.get("sarm"))
        teacher_boxes, teacher_scores = split(doc.get("teacher"))
        at = doc.get("at", 0.0)
        return AuditFrame(
            sarm_boxes,
            sarm_scores,
            teacher_boxes,
            teacher_scores,
            float(at) if isinstance(at, int | float) else 0.0,
        )


def _round(value: float) -> float:
    return round(float(value), 2)


def window_agreement(
    frames: Sequence[AuditFrame], *, sarm_conf: float, teacher_conf: float, teacher_floor: float = 0.0
) -> Agreement:
    """SARM's AP50 and count error against the teacher over ``frames`` (see the module docstring).

    The AP50 is None when the teacher saw nobody in any frame and SARM nobody either (nothing to
    disagree on counts as agreeing on the count: the count error is then 0)."""
    if not frames:
        return Agreement()
    images: list[ImageRecord] = []
    truth: dict[str | int, list[GroundTruth]] = {}
    detections: list[DetectionRecord] = []
    for i, frame in enumerate(frames):
        images.append(ImageRecord(i, f"{i}.jpg", 1, 1))
        keep = frame.teacher_scores >= teacher_floor
        truth[i] = [
            GroundTruth(i, box.astype(np.float64), ignore=bool(score < teacher_conf))
            for box, score in zip(frame.teacher_boxes[keep], frame.teacher_scores[keep], strict=True)
        ]
        detections += [
            DetectionRecord(i, box.astype(np.float64), float(score))
            for box, score in zip(frame.sarm_boxes, frame.sarm_scores, strict=True)
        ]
    result = evaluate(Dataset(images, truth), detections, conf=sarm_conf)
    return Agreement(result.ap50, result.count_mae, len(frames), result.count_bias)


def teacher_unreliable(image: np.ndarray, *, min_brightness: float, max_noise: float) -> str | None:
    """Why the teacher cannot be trusted on ``image`` (``[H, W, 3]`` uint8 BGR), or None when it can."""
    level = brightness(image, 90)
    if level < min_brightness:
        return f"too dark for the teacher (brightness {level:.0f} < {min_brightness:g})"
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    noise = float(np.median(np.abs(cv2.Laplacian(grey, cv2.CV_16S))))
    if noise > max_noise:
        return f"too noisy for the teacher (noise {noise:.1f} > {max_noise:g})"
    return None
