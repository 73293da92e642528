"""Pseudo-labels from the teacher, written as a CEPDOF-format dataset (``occupancy label``, ``adapt``).

``DIR/images/<name>.jpg`` and ``DIR/annotations.json``; every annotation has the teacher's ``score``.
Boxes scoring at least ``conf`` are people; those between ``floor`` and ``conf`` are kept with
``ignore: 1``: evaluation counts them neither as misses nor as false positives, and training neither
teaches nor suppresses them (``models.loss``'s ignore flag).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from models.data.formats import Dataset, GroundTruth, ImageRecord, write_dataset
from models.errors import DataError


class FrameDetector(Protocol):
    def detect(self, frame_bgr: np.ndarray) -> Any: ...


@dataclass(frozen=True)
class LabelSummary:
    """What ``label_frames`` wrote: frames, confident people, unsure (ignored) boxes, thresholds."""

    frames: int
    people: int
    ignored: int
    conf: float
    floor: float
    annotations: Path


def label_frames(
    teacher: FrameDetector,
    frames: Iterable[tuple[str, np.ndarray]],
    out: Path,
    *,
    conf: float,
    floor: float,
    jpeg_quality: int = 95,
) -> LabelSummary:
    """Label ``(name, [H, W, 3] uint8 BGR)`` frames with ``teacher`` (which must keep boxes down to
    ``floor``) into the dataset folder ``out``. Raises ``DataError`` for a repeated name or an
    unwritable folder."""
    if not 0.0 <= floor <= conf <= 1.0:
        raise ValueError(f"need 0 <= floor <= conf <= 1, got floor {floor}, conf {conf}")
    (out / "images").mkdir(parents=True, exist_ok=True)
    images: list[ImageRecord] = []
    annotations: dict[Any, list[GroundTruth]] = {}
    people = ignored = 0
    for name, image in frames:
        if name in annotations:
            raise DataError(str(out), name, "two frames have this name: rename one of the inputs")
        file_name = f"images/{name}.jpg"
        if not cv2.imwrite(str(out / file_name), image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]):
            raise DataError(str(out / file_name), "", "cannot write the image")
        found = teacher.detect(image)
        keep = found.scores >= floor
        boxes, scores = found.boxes[keep], found.scores[keep]
        images.append(ImageRecord(name, file_name, image.shape[1], image.shape[0]))
        annotations[name] = [
            GroundTruth(name, box.astype(np.float64), ignore=bool(score < conf), score=round(float(score), 4))
            for box, score in zip(boxes, scores, strict=True)
        ]
        sure = int((scores >= conf).sum())
        people += sure
        ignored += len(scores) - sure
    write_dataset(out / "annotations.json", Dataset(images, annotations))
    return LabelSummary(len(images), people, ignored, conf, floor, out / "annotations.json")
