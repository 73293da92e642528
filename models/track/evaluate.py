"""MOT metrics (MOTA, IDF1, ID switches, ...) of rotated-box tracks, computed with ``motmetrics``.

Ground truth and tracker output are per-frame lists of ``(id, box)``; a tracked box matches a true
box when their exact rotated IoU is at least ``iou_threshold`` (CLEAR-MOT matching as motmetrics does
it, with the distance ``1 - IoU``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from models.boxes import BOX_DIM
from models.iou import rotated_iou

FrameTracks = tuple[Sequence[int], np.ndarray]
"""One frame's ids ``[K]`` and boxes ``[K, 5]``."""


@dataclass(frozen=True)
class MotMetrics:
    """The figures of one evaluation (ratios in ``[0, 1]``, MOTA may be negative)."""

    mota: float
    motp: float
    idf1: float
    idp: float
    idr: float
    precision: float
    recall: float
    id_switches: int
    fragmentations: int
    false_positives: int
    misses: int
    objects: int
    unique_objects: int
    mostly_tracked: int
    mostly_lost: int
    frames: int

    def as_dict(self) -> dict[str, float | int]:
        """Plain ``{name: value}`` (JSON-ready)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _boxes(rows: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.asarray(rows, dtype=np.float64).reshape(-1, BOX_DIM))


def mot_metrics(
    gt: Mapping[str, FrameTracks] | Sequence[FrameTracks],
    dt: Mapping[str, FrameTracks] | Sequence[FrameTracks],
    iou_threshold: float = 0.5,
) -> MotMetrics:
    """CLEAR-MOT and identity metrics of tracker output against ground truth.

    Args:
        gt: per frame (a list in frame order, or a mapping frame key -> entry, iterated in sorted key
            order) the true ids ``[K]`` and boxes ``[K, 5]``.
        dt: the tracker's ids and boxes, the same way; a frame missing from ``dt`` has no output.
        iou_threshold: least rotated IoU of a match.

    Returns:
        ``MotMetrics`` (motmetrics' ``mota``, ``idf1``, ``num_switches`` and the rest).
    """
    try:
        import motmetrics as mm
    except ImportError:
        from models.errors import UsageError

        raise UsageError("MOT metrics need motmetrics: pip install 'fisheye-occupancy[train]'") from None

    if isinstance(gt, Mapping):
        keys = sorted(gt)
        gt_frames = [gt[k] for k in keys]
        dt_map = dt if isinstance(dt, Mapping) else dict(zip(keys, dt, strict=False))
        empty: FrameTracks = ([], np.zeros((0, BOX_DIM)))
        dt_frames = [dt_map.get(k, empty) for k in keys]
    else:
        gt_frames = list(gt)
        dt_list = list(dt.values()) if isinstance(dt, Mapping) else list(dt)
        if len(dt_list) != len(gt_frames):
            raise ValueError(f"{len(gt_frames)} ground-truth frames but {len(dt_list)} tracker frames")
        dt_frames = dt_list
    acc = mm.MOTAccumulator(auto_id=True)
    for (gi, gb), (di, db) in zip(gt_frames, dt_frames, strict=True):
        a, b = _boxes(gb), _boxes(db)
        dist = 1.0 - rotated_iou(a, b).numpy()
        dist[dist > 1.0 - iou_threshold] = np.nan
        acc.update([int(i) for i in gi], [int(i) for i in di], dist)
    names = ["mota", "motp", "idf1", "idp", "idr", "precision", "recall", "num_switches",
             "num_fragmentations", "num_false_positives", "num_misses", "num_objects",
             "num_unique_objects", "mostly_tracked", "mostly_lost", "num_frames"]  # fmt: skip
    summary = mm.metrics.create().compute(acc, metrics=names, name="all")
    row = {k: summary.loc["all", k] for k in names}

    def ratio(key: str) -> float:
        v = float(row[key])
        return 0.0 if np.isnan(v) else v

    return MotMetrics(
        mota=ratio("mota"),
        motp=1.0 - ratio("motp") if row["num_objects"] else 0.0,  # motmetrics' MOTP is a mean distance
        idf1=ratio("idf1"),
        idp=ratio("idp"),
        idr=ratio("idr"),
        precision=ratio("precision"),
        recall=ratio("recall"),
        id_switches=int(row["num_switches"]),
        fragmentations=int(row["num_fragmentations"]),
        false_positives=int(row["num_false_positives"]),
        misses=int(row["num_misses"]),
        objects=int(row["num_objects"]),
        unique_objects=int(row["num_unique_objects"]),
        mostly_tracked=int(row["mostly_tracked"]),
        mostly_lost=int(row["mostly_lost"]),
        frames=int(row["num_frames"]),
    )
