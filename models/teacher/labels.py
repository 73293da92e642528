"""Pseudo-labels from the teacher, written as a CEPDOF-format dataset (``occupancy label``, ``adapt``).

``DIR/images/<name>.jpg`` and ``DIR/annotations.json``; every annotation has the teacher's ``score``
and a ``source``: ``teacher``, or ``filled`` for a box that ``label_bursts`` added where a person
tracked through a burst of consecutive frames was missed (``models.teacher.refine``; there the
scores are the tracks' mean scores). Boxes scoring at least ``conf`` are people; those between
``floor`` and ``conf`` are kept with ``ignore: 1``: evaluation counts them neither as misses nor as
false positives, and training neither teaches nor suppresses them (``models.loss``'s ignore flag).
``load_dataset`` reads the files back (it passes over the ``source`` key).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from models.data.formats import Dataset, GroundTruth, ImageRecord, dataset_dict
from models.errors import DataError
from models.files import atomic_write
from models.teacher.refine import BurstFrame, RefineConfig, RefinedFrame, refine_burst


class FrameDetector(Protocol):
    def detect(self, frame_bgr: np.ndarray) -> Any: ...


@dataclass(frozen=True)
class LabelSummary:
    """What ``label_frames`` / ``label_bursts`` wrote: frames, confident people, unsure (ignored)
    boxes, thresholds; with refinement also the boxes filled in and the one-frame boxes dropped."""

    frames: int
    people: int
    ignored: int
    conf: float
    floor: float
    annotations: Path
    filled: int = 0
    dropped: int = 0


Burst = Sequence[tuple[str, np.ndarray, float]]
"""Consecutive frames ``(name, [H, W, 3] uint8 BGR, time)``; time in seconds or frame index."""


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
    bursts = ([(name, image, 0.0)] for name, image in frames)
    return label_bursts(teacher, bursts, out, conf=conf, floor=floor, refine=None, jpeg_quality=jpeg_quality)


def label_bursts(
    teacher: FrameDetector,
    bursts: Iterable[Burst],
    out: Path,
    *,
    conf: float,
    floor: float,
    refine: RefineConfig | None,
    jpeg_quality: int = 95,
) -> LabelSummary:
    """``label_frames`` for bursts of consecutive frames: with ``refine``, each burst's teacher boxes
    are refined across its frames (``models.teacher.refine``) before the bands are applied to their
    (track mean) scores. Every annotation has ``score`` and ``source`` (``teacher``, or ``filled``
    for a box the refinement added)."""
    if not 0.0 <= floor <= conf <= 1.0:
        raise ValueError(f"need 0 <= floor <= conf <= 1, got floor {floor}, conf {conf}")
    (out / "images").mkdir(parents=True, exist_ok=True)
    images: list[ImageRecord] = []
    annotations: dict[Any, list[GroundTruth]] = {}
    sources: list[str] = []  # in the order dataset_dict writes the annotations
    filled = dropped = 0
    for burst in bursts:
        found = []
        for name, image, time in burst:
            if name in annotations:
                raise DataError(str(out), name, "two frames have this name: rename one of the inputs")
            file_name = f"images/{name}.jpg"
            if not cv2.imwrite(str(out / file_name), image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]):
                raise DataError(str(out / file_name), "", "cannot write the image")
            images.append(ImageRecord(name, file_name, image.shape[1], image.shape[0]))
            annotations[name] = []
            dets = teacher.detect(image)
            keep = dets.scores >= floor
            found.append(BurstFrame(dets.boxes[keep], dets.scores[keep], time))
        refined = _refined(found, burst, refine)
        for (name, _image, _time), raw, labels in zip(burst, found, refined, strict=True):
            dropped += len(raw.scores) - int((~labels.filled).sum())
            filled += int(labels.filled.sum())
            annotations[name] = [
                GroundTruth(name, box, ignore=bool(score < conf), score=round(float(score), 4))
                for box, score in zip(labels.boxes, labels.scores, strict=True)
            ]
            sources += labels.sources
    total = sum(len(anns) for anns in annotations.values())
    people = sum(not a.ignore for anns in annotations.values() for a in anns)
    doc = dataset_dict(Dataset(images, annotations))
    for ann, source in zip(doc["annotations"], sources, strict=True):
        ann["source"] = source
    text = json.dumps(doc, allow_nan=False)
    atomic_write(out / "annotations.json", lambda fh: fh.write(text), binary=False)
    return LabelSummary(
        len(images), people, total - people, conf, floor, out / "annotations.json", filled, dropped
    )


def _refined(found: list[BurstFrame], burst: Burst, refine: RefineConfig | None) -> list[RefinedFrame]:
    """The burst's labels: refined when ``refine`` and the burst has frames, else the teacher's."""
    if refine is None or not found:
        return [
            RefinedFrame(
                f.boxes.astype(np.float64),
                f.scores.astype(np.float64),
                np.zeros(len(f.scores), bool),
                np.zeros(len(f.scores), np.int64),
            )
            for f in found
        ]
    height, width = burst[0][1].shape[:2]
    return refine_burst(found, width, height, refine)
