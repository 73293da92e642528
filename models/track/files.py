"""Tracking evaluation from files: ground truth with ``person_id`` (``occupancy synth --sequence``,
CEPDOF-style COCO JSON) against ``occupancy detect --track --json`` results (each with ``track_id``),
and door in/out counts against a clip's true crossings.

A clip's JSON (``models.synth.dataset.render_dataset``) may carry ``lines`` (``{"id", "points":
[[x1, y1], [x2, y2]], "in_side"}``, pixels) and ``crossings`` (``{"line", "person_id", "direction",
"frame"}``); then the tracks are run through ``LineCounter`` on those lines and each true crossing
counts as found when a tracked crossing of the same line and direction lies within ``window`` frames
(one-to-one, nearest first).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from models.boxes import BOX_DIM
from models.data.formats import Dataset, load_dataset
from models.errors import DataError
from models.track.counting import Line, LineCounter
from models.track.evaluate import FrameTracks, MotMetrics, mot_metrics


def gt_tracks(dataset: Dataset) -> list[FrameTracks]:
    """Per image of ``dataset`` (file order): person ids ``[K]`` and boxes ``[K, 5]`` (``ignore`` and
    crowd regions and boxes without a ``person_id`` left out)."""
    out: list[FrameTracks] = []
    for image in dataset.images:
        anns = [
            a
            for a in dataset.annotations_by_image[image.id]
            if a.person_id is not None and not a.iscrowd and not a.ignore
        ]
        boxes = np.array([a.bbox for a in anns], dtype=np.float64).reshape(-1, BOX_DIM)
        out.append(([int(a.person_id) for a in anns if a.person_id is not None], boxes))
    return out


def load_track_results(path: str | os.PathLike[str], dataset: Dataset) -> list[FrameTracks]:
    """``occupancy detect --track --json`` output aligned with ``dataset``'s images -> per image the
    track ids ``[K]`` and boxes ``[K, 5]``.

    Raises:
        DataError: not a JSON list, a result without an integer ``track_id`` or a 5-number ``bbox``,
            or an ``image_id`` that is not in the ground truth (names the file and the item).
    """
    src = str(path)
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(src, "", f"cannot read the file ({err})") from None
    except json.JSONDecodeError as err:
        raise DataError(src, "", f"not JSON ({err.msg} at line {err.lineno} column {err.colno})") from None
    if not isinstance(doc, list):
        raise DataError(src, "", "expected a JSON list of tracked detections")
    index = {image.id: k for k, image in enumerate(dataset.images)}
    ids: list[list[int]] = [[] for _ in dataset.images]
    boxes: list[list[list[float]]] = [[] for _ in dataset.images]
    for i, raw in enumerate(doc):
        item = f"[{i}]"
        if not isinstance(raw, dict):
            raise DataError(src, item, "expected an object")
        tid = raw.get("track_id")
        if not isinstance(tid, int) or isinstance(tid, bool):
            raise DataError(
                src, f"{item}.track_id", f"expected an integer, got {tid!r} (run detect with --track)"
            )
        bbox = raw.get("bbox")
        if (
            not isinstance(bbox, list)
            or len(bbox) != BOX_DIM
            or not all(isinstance(v, (int, float)) for v in bbox)
        ):
            raise DataError(src, f"{item}.bbox", f"expected 5 numbers [cx, cy, w, h, deg], got {bbox!r}")
        k = index.get(raw.get("image_id"))  # type: ignore[arg-type]
        if k is None:
            raise DataError(
                src, f"{item}.image_id", f"unknown image id {raw.get('image_id')!r} (not in the ground truth)"
            )
        ids[k].append(tid)
        boxes[k].append([float(v) for v in bbox])
    return [(i, np.array(b, dtype=np.float64).reshape(-1, BOX_DIM)) for i, b in zip(ids, boxes, strict=True)]


@dataclass(frozen=True)
class LineReport:
    """In/out figures of one line: true and tracked totals, true crossings found, tracked ones extra."""

    line: str
    gt_in: int
    gt_out: int
    dt_in: int
    dt_out: int
    found: int
    extra: int


@dataclass(frozen=True)
class CrossingReport:
    """Door in/out figures of a clip: ``found / crossings`` is the share of true crossings counted."""

    lines: list[LineReport] = field(default_factory=list)

    @property
    def crossings(self) -> int:
        return sum(r.gt_in + r.gt_out for r in self.lines)

    @property
    def found(self) -> int:
        return sum(r.found for r in self.lines)

    @property
    def extra(self) -> int:
        return sum(r.extra for r in self.lines)

    def as_dict(self) -> dict[str, Any]:
        share = self.found / self.crossings if self.crossings else None
        return {
            "crossings": self.crossings,
            "crossings_found": self.found,
            "crossings_extra": self.extra,
            "crossing_exact": share,
            "lines": {
                r.line: {k: getattr(r, k) for k in ("gt_in", "gt_out", "dt_in", "dt_out", "found", "extra")}
                for r in self.lines
            },
        }


def default_hysteresis(width: int) -> float:
    """The line dead band for ``width``-pixel images: 0.5% of the width, at least 1 pixel (3 at 608)."""
    return max(1.0, 0.005 * width)


def lines_of(doc: dict[str, Any]) -> list[Line]:
    """The ``lines`` of a clip's JSON as ``Line`` objects."""
    out = []
    for raw in doc.get("lines") or []:
        (x1, y1), (x2, y2) = raw["points"]
        out.append(
            Line(str(raw["id"]), (float(x1), float(y1)), (float(x2), float(y2)), raw.get("in_side", "right"))
        )
    return out


def crossing_report(
    doc: dict[str, Any],
    dt: list[FrameTracks],
    window: int = 15,
    hysteresis: float | None = None,
    min_frames: int = 1,
    end_margin: float | None = None,
    **counter_options: Any,
) -> CrossingReport:
    """Door in/out of the tracks ``dt`` (per frame, in the clip's frame order) against ``doc``'s true
    crossings; ``window`` frames of slack between a true crossing and the tracked one;
    ``end_margin`` (a share of each line's length) defaults to ``LineCounter``'s.
    ``hysteresis`` (pixels) defaults to ``default_hysteresis`` of the clip's image width;
    ``counter_options``: other ``LineCounter`` settings (``vanish_after``, ``forget_after``)."""
    if hysteresis is None:
        images = doc.get("images") or [{}]
        hysteresis = default_hysteresis(int(images[0].get("width") or 608))
    report = []
    for line in lines_of(doc):
        counter = LineCounter(line, hysteresis=hysteresis, min_frames=min_frames, **counter_options)
        if end_margin is not None:
            counter.end_margin = end_margin
        tracked: list[tuple[int, str]] = []
        for ids, boxes in dt:
            for c in counter.update(np.asarray(ids, dtype=np.int64), boxes[:, :2]):
                tracked.append((c.frame, c.direction))
        truth = [
            (int(c["frame"]), str(c["direction"])) for c in doc.get("crossings") or [] if c["line"] == line.id
        ]
        used = [False] * len(tracked)
        found = 0
        for frame, direction in sorted(truth):
            best, best_gap = -1, window + 1
            for k, (f, d) in enumerate(tracked):
                if not used[k] and d == direction and abs(f - frame) < best_gap:
                    best, best_gap = k, abs(f - frame)
            if best >= 0:
                used[best] = True
                found += 1
        report.append(LineReport(
            line.id,
            sum(d == "in" for _, d in truth),
            sum(d == "out" for _, d in truth),
            counter.total_in,
            counter.total_out,
            found,
            used.count(False),
        ))  # fmt: skip
    return CrossingReport(report)


def evaluate_track_files(
    gt_path: str | os.PathLike[str],
    dt_path: str | os.PathLike[str],
    iou_threshold: float = 0.5,
    window: int = 15,
) -> tuple[MotMetrics, CrossingReport]:
    """MOT metrics and door in/out figures of a tracked-detections file against a clip's ground truth."""
    dataset = load_dataset(gt_path)
    dt = load_track_results(dt_path, dataset)
    metrics = mot_metrics(gt_tracks(dataset), dt, iou_threshold)
    doc = json.loads(Path(gt_path).read_text()) if Path(gt_path).is_file() else {}
    return metrics, crossing_report(doc, dt, window)
