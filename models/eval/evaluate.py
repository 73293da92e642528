"""``evaluate``: detections against a ground-truth dataset, with the CEPDOF protocol and counting.

Beside COCO's AP (``models.eval.protocol``) it reports, at a confidence threshold ``conf``:
precision, recall and F1 from the same matching at IoU 0.5 (a detection matched to an ignored gt
counts neither way), and counting errors per image. An image's predicted count is the number of its
detections with ``score >= conf`` (all of them, not only the ``max_dets`` best) that are not matched
at IoU 0.5 to an ignored (or crowd) ground truth; its true count is the number of ground truths that
are neither crowd nor ignored. Errors are ``predicted - true``. An ignored box thus counts on neither
side, as in AP: when the truth is a teacher's labels with its unsure boxes ignored (site adaptation,
the audit), a person the teacher was unsure of is neither missed nor made up, whichever detector is
counting. With labels that ignore nothing (hand labels) the count is every confident detection.

Detections whose image is not in the ground truth are refused with ``DataError``, as pycocotools'
``loadRes`` refuses them: they would otherwise be silently dropped from the score. A detection's
``image_id`` is matched loosely (``Dataset.match_image_id``: same value, same printed value, or the
image's file stem) so that ``occupancy detect`` output, named by file stem, evaluates directly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.boxes import BOX_DIM
from models.data.formats import Dataset, DetectionRecord, ImageId
from models.errors import DataError
from models.eval.protocol import (
    IOU_THRESHOLDS,
    MAX_DETS,
    RECALL_THRESHOLDS,
    ImageMatch,
    accumulate,
    average_precision,
    match,
    overlaps_pairs,
    sort_image,
)

_PAIR_CHUNK = 200_000

DEFAULT_CONF = 0.3


QUALITY_KEYS = ("ap", "ap50", "ap75", "precision", "recall", "f1")
"""The detection quality figures of :meth:`EvalResult.summary` (fractions in [0, 1])."""
COUNT_KEYS = ("count_mae", "count_rmse", "count_exact", "count_bias")
"""The per-image count error figures of :meth:`EvalResult.summary`."""
SUMMARY_KEYS = (
    *QUALITY_KEYS,
    "conf",
    "tp",
    "fp",
    "fn",
    *COUNT_KEYS,
    "images",
    "gt",
    "gt_ignored",
    "dt",
    "max_dets",
)
"""Every key of :meth:`EvalResult.summary`, in order (the ``occupancy eval --json`` object)."""


@dataclass(frozen=True)
class ImageEval:
    """One image at the confidence threshold: true and predicted counts, TP/FP/FN at IoU 0.5."""

    image_id: ImageId
    gt_count: int
    dt_count: int
    tp: int
    fp: int
    fn: int

    @property
    def count_error(self) -> int:
        return self.dt_count - self.gt_count


@dataclass(frozen=True, eq=False)
class EvalResult:
    """Everything ``evaluate`` measures.

    ``precision_curve`` ``[T, R]`` is COCO's interpolated precision at ``iou_thresholds [T]`` and
    ``recall_thresholds [R]`` (-1 where undefined). Metrics that are undefined (AP without any
    non-ignored gt, precision without detections, ...) are None.
    """

    ap: float | None
    ap50: float | None
    ap75: float | None
    conf: float
    precision: float | None
    recall: float | None
    f1: float | None
    tp: int
    fp: int
    fn: int
    count_mae: float | None
    count_rmse: float | None
    count_exact: float | None
    count_bias: float | None
    images: int
    gt: int
    gt_ignored: int
    dt: int
    max_dets: int
    iou_thresholds: np.ndarray
    recall_thresholds: np.ndarray
    precision_curve: np.ndarray
    max_recall: np.ndarray
    per_image: list[ImageEval] = field(default_factory=list)
    counted_scores: dict[ImageId, np.ndarray] = field(default_factory=dict)
    """Per image, ``[K]`` the scores of the detections that count (not matched to an ignored gt),
    for counting at other thresholds (``count_errors_at``)."""

    def count_errors_at(self, conf: float) -> np.ndarray:
        """``[images]`` predicted minus true counts at threshold ``conf``, in ``per_image`` order."""
        return np.array(
            [
                int(np.count_nonzero(self.counted_scores[e.image_id] >= conf)) - e.gt_count
                for e in self.per_image
            ],
            dtype=np.int64,
        )

    def summary(self) -> dict[str, Any]:
        """The scalar figures as a JSON-ready dict (the ``occupancy eval --json`` object)."""
        return {k: getattr(self, k) for k in SUMMARY_KEYS}

    def per_image_dicts(self) -> list[dict[str, Any]]:
        return [
            {
                "image_id": e.image_id,
                "gt": e.gt_count,
                "count": e.dt_count,
                "error": e.count_error,
                "tp": e.tp,
                "fp": e.fp,
                "fn": e.fn,
            }
            for e in self.per_image
        ]


def evaluate(
    gt: Dataset,
    detections: Sequence[DetectionRecord],
    *,
    conf: float = DEFAULT_CONF,
    max_dets: int = MAX_DETS,
    dt_source: str = "detections",
) -> EvalResult:
    """Evaluate ``detections`` against ``gt`` (see the module docstring); ``dt_source`` names the
    detections in error messages."""
    if not math.isfinite(conf):
        raise ValueError(f"conf must be finite, got {conf}")
    if max_dets < 1:
        raise ValueError(f"max_dets must be at least 1, got {max_dets}")
    by_image: dict[ImageId, list[int]] = {image.id: [] for image in gt.images}
    for i, det in enumerate(detections):
        key = gt.match_image_id(det.image_id)
        if key is None:
            where = f" of {gt.source_path}" if gt.source_path else ""
            raise DataError(dt_source, f"[{i}].image_id", f"{det.image_id!r} is not an image{where}")
        by_image[key].append(i)

    all_boxes = (
        np.stack([np.asarray(d.bbox, dtype=np.float64) for d in detections])
        if detections
        else np.zeros((0, BOX_DIM))
    )
    all_scores = np.array([d.score for d in detections], dtype=np.float64)

    # Pass 1: each image in COCO's order; every (detection, gt) pair of an image, for one batched
    # exact-IoU call over all images.
    order = _evaluation_order(gt)
    prepared = []
    pair_dt: list[np.ndarray] = []
    pair_gt: list[np.ndarray] = []
    pair_crowd: list[np.ndarray] = []
    for image_id in order:
        anns = gt.annotations_by_image.get(image_id, [])
        idx = np.asarray(by_image[image_id], dtype=np.int64)
        crowd = np.array([a.iscrowd for a in anns], dtype=bool)
        ignore = np.array([a.ignore for a in anns], dtype=bool)
        dt_order, gt_order = sort_image(all_scores[idx], crowd, ignore, max_dets)
        dt_idx = idx[dt_order]
        gt_boxes = gt.boxes(image_id)[gt_order]
        crowd, ignored = crowd[gt_order], (crowd | ignore)[gt_order]
        prepared.append((image_id, idx, dt_order, dt_idx, crowd, ignored))
        if len(dt_idx) and len(gt_boxes):
            d, g = np.meshgrid(dt_idx, np.arange(len(gt_boxes)), indexing="ij")
            pair_dt.append(all_boxes[d.reshape(-1)])
            pair_gt.append(gt_boxes[g.reshape(-1)])
            pair_crowd.append(crowd[g.reshape(-1)])
    flat_ious = _batched_overlaps(pair_dt, pair_gt, pair_crowd, float(IOU_THRESHOLDS.min()))

    # Pass 2: greedy matching per image, then the operating point and counts at ``conf``.
    matches: list[ImageMatch] = []
    per_image: list[ImageEval] = []
    counted_scores: dict[ImageId, np.ndarray] = {}
    n_gt = n_ignored = 0
    start = 0
    for image_id, idx, dt_order, dt_idx, crowd, ignored in prepared:
        n_pairs = len(dt_idx) * len(crowd)
        ious = flat_ious[start : start + n_pairs].reshape(len(dt_idx), len(crowd))
        start += n_pairs
        m = match(ious, all_scores[dt_idx], crowd, ignored, IOU_THRESHOLDS)
        if len(crowd) or len(idx):
            matches.append(m)  # COCO skips images with neither
        n_gt += len(crowd)
        n_ignored += int(np.count_nonzero(ignored))
        confident = m.scores >= conf
        tp = int(np.count_nonzero(m.dt_matched[0] & ~m.dt_ignored[0] & confident))
        fp = int(np.count_nonzero(~m.dt_matched[0] & ~m.dt_ignored[0] & confident))
        true_count = int(np.count_nonzero(~ignored))
        beyond_max_dets = np.delete(all_scores[idx], dt_order)
        counted = np.concatenate([m.scores[~m.dt_ignored[0]], beyond_max_dets])
        counted_scores[image_id] = counted
        dt_count = int(np.count_nonzero(counted >= conf))
        per_image.append(ImageEval(image_id, true_count, dt_count, tp, fp, true_count - tp))

    acc = accumulate(matches, IOU_THRESHOLDS, RECALL_THRESHOLDS)
    tp = sum(e.tp for e in per_image)
    fp = sum(e.fp for e in per_image)
    fn = sum(e.fn for e in per_image)
    precision = tp / (tp + fp) if tp + fp else None
    recall = tp / (tp + fn) if tp + fn else None
    f1 = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else None
    errors = np.array([e.count_error for e in per_image], dtype=np.float64)
    has_images = errors.size > 0
    return EvalResult(
        ap=average_precision(acc.precision),
        ap50=average_precision(acc.precision[0]),
        ap75=average_precision(acc.precision[5]),
        conf=float(conf),
        precision=precision,
        recall=recall,
        f1=f1,
        tp=tp,
        fp=fp,
        fn=fn,
        count_mae=float(np.abs(errors).mean()) if has_images else None,
        count_rmse=float(np.sqrt((errors**2).mean())) if has_images else None,
        count_exact=float((errors == 0).mean()) if has_images else None,
        count_bias=float(errors.mean()) if has_images else None,
        images=len(gt.images),
        gt=n_gt,
        gt_ignored=n_ignored,
        dt=len(detections),
        max_dets=max_dets,
        iou_thresholds=IOU_THRESHOLDS.copy(),
        recall_thresholds=RECALL_THRESHOLDS.copy(),
        precision_curve=acc.precision,
        max_recall=acc.recall,
        per_image=per_image,
        counted_scores=counted_scores,
    )


def _batched_overlaps(
    dt: list[np.ndarray], gt: list[np.ndarray], crowd: list[np.ndarray], floor: float
) -> np.ndarray:
    """``overlaps_pairs`` of the concatenated ``[K_i, 5]`` pair lists -> ``[sum K_i]``, computed
    exactly only where an upper bound reaches ``floor`` (the lowest IoU threshold); the others are
    left 0, which matches nothing either way."""
    if not dt:
        return np.zeros(0)
    a, b, c = np.concatenate(dt), np.concatenate(gt), np.concatenate(crowd)
    out = np.zeros(len(a))
    todo = np.flatnonzero(_overlap_upper_bound(a, b, c) >= floor - 1e-9)
    for i in range(0, len(todo), _PAIR_CHUNK):
        part = todo[i : i + _PAIR_CHUNK]
        out[part] = overlaps_pairs(a[part], b[part], c[part])
    return out


def _overlap_upper_bound(dt: np.ndarray, gt: np.ndarray, crowd: np.ndarray) -> np.ndarray:
    """An upper bound of the COCO overlap of paired boxes ``[K, 5]``: the intersection of two rotated
    boxes is at most that of their axis-aligned bounding boxes, and at most the smaller area."""

    def extents(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rad = np.deg2rad(boxes[:, 4])
        cos, sin = np.abs(np.cos(rad)), np.abs(np.sin(rad))
        hw, hh = np.clip(boxes[:, 2], 0, None) / 2, np.clip(boxes[:, 3], 0, None) / 2
        return hw * cos + hh * sin, hw * sin + hh * cos

    (ax, ay), (bx, by) = extents(dt), extents(gt)
    ix = np.clip(np.minimum(dt[:, 0] + ax, gt[:, 0] + bx) - np.maximum(dt[:, 0] - ax, gt[:, 0] - bx), 0, None)
    iy = np.clip(np.minimum(dt[:, 1] + ay, gt[:, 1] + by) - np.maximum(dt[:, 1] - ay, gt[:, 1] - by), 0, None)
    area_dt = np.clip(dt[:, 2], 0, None) * np.clip(dt[:, 3], 0, None)
    area_gt = np.clip(gt[:, 2], 0, None) * np.clip(gt[:, 3], 0, None)
    inter = np.minimum(ix * iy, np.minimum(area_dt, area_gt))
    with np.errstate(divide="ignore", invalid="ignore"):
        iou = np.where(inter > 0, inter / (area_dt + area_gt - inter), 0.0)
        over_dt = np.where(inter > 0, inter / area_dt, 0.0)
    return np.where(crowd, over_dt, iou)


def _evaluation_order(gt: Dataset) -> list[ImageId]:
    """Image ids sorted as COCOeval sorts them (score ties across images break in this order)."""
    ids = [image.id for image in gt.images]
    if all(isinstance(i, int) for i in ids) or all(isinstance(i, str) for i in ids):
        return sorted(ids)
    return sorted(ids, key=lambda i: (isinstance(i, str), str(i)))
