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
    only_at: float | None = None,
    also: Sequence[LabelOutput] = (),
    jpeg_quality: int = 95,
) -> LabelSummary:
    """``label_frames`` for bursts of consecutive frames: with ``refine``, each burst's teacher boxes
    are refined across its frames (``models.teacher.refine``) before the bands are applied to their
    (track mean) scores. Every annotation has ``score`` and ``source`` (``teacher``, or ``filled``
    for a box the refinement added). With ``only_at``, only each burst's frames at that time are
    written; the others only inform their refinement. Each of ``also`` is another dataset written
    from the same teacher passes."""
    if not 0.0 <= floor <= conf <= 1.0:
        raise ValueError(f"need 0 <= floor <= conf <= 1, got floor {floor}, conf {conf}")
    outputs = [LabelOutput(out, refine is not None, only_at), *also]
    writers = [_DatasetWriter(o.folder, conf, jpeg_quality) for o in outputs]
    filled = dropped = 0
    for burst in bursts:
        found = []
        for _name, image, time in burst:
            dets = teacher.detect(image)
            keep = dets.scores >= floor
            found.append(BurstFrame(dets.boxes[keep], dets.scores[keep], time))
        raw = _refined(found, burst, None)
        refined = raw if refine is None else _refined(found, burst, refine)
        for (name, image, time), mine, labels in zip(burst, raw, refined, strict=True):
            for output, writer in zip(outputs, writers, strict=True):
                if output.only_at in (None, time):
                    writer.add(name, image, labels if output.refined else mine)
            if only_at not in (None, time):
                continue
            dropped += len(mine.scores) - int((~labels.filled).sum())
            filled += int(labels.filled.sum())
    people, total = writers[0].finish()
    for writer in writers[1:]:
        writer.finish()
    frames = len(writers[0].images)
    return LabelSummary(
        frames, people, total - people, conf, floor, out / "annotations.json", filled, dropped
    )


@dataclass(frozen=True)
class LabelOutput:
    """A dataset ``label_bursts`` writes: into ``folder``, the labels refined across the burst or the
    teacher's own (``refined``), of every frame or only those at time ``only_at``."""

    folder: Path
    refined: bool = True
    only_at: float | None = None


class _DatasetWriter:
    """A CEPDOF dataset folder written a frame at a time (``out/images/<name>.jpg``) and its
    ``annotations.json`` at ``finish``: boxes scoring under ``conf`` are ignored."""

    def __init__(self, out: Path, conf: float, jpeg_quality: int) -> None:
        self.out, self.conf, self.jpeg_quality = out, conf, jpeg_quality
        (out / "images").mkdir(parents=True, exist_ok=True)
        self.images: list[ImageRecord] = []
        self.annotations: dict[Any, list[GroundTruth]] = {}
        self.sources: list[str] = []  # in the order dataset_dict writes the annotations

    def add(self, name: str, image: np.ndarray, labels: RefinedFrame) -> None:
        if name in self.annotations:
            raise DataError(str(self.out), name, "two frames have this name: rename one of the inputs")
        file_name = f"images/{name}.jpg"
        if not cv2.imwrite(str(self.out / file_name), image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality]):
            raise DataError(str(self.out / file_name), "", "cannot write the image")
        self.images.append(ImageRecord(name, file_name, image.shape[1], image.shape[0]))
        self.annotations[name] = [
            GroundTruth(name, box, ignore=bool(score < self.conf), score=round(float(score), 4))
            for box, score in zip(labels.boxes, labels.scores, strict=True)
        ]
        self.sources += labels.sources

    def finish(self) -> tuple[int, int]:
        """Write ``annotations.json``; the people (score >= ``conf``) and all the boxes written."""
        total = sum(len(anns) for anns in self.annotations.values())
        people = sum(not a.ignore for anns in self.annotations.values() for a in anns)
        doc = dataset_dict(Dataset(self.images, self.annotations))
        for ann, source in zip(doc["annotations"], self.sources, strict=True):
            ann["source"] = source
        text = json.dumps(doc, allow_nan=False)
        atomic_write(self.out / "annotations.json", lambda fh: fh.write(text), binary=False)
        return people, total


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
