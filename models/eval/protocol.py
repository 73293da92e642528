"""The CEPDOF evaluation protocol: pycocotools' ``COCOeval`` semantics with exact rotated IoU.

Per image (``match_image``), as ``COCOeval.evaluateImg`` does for one category and area 'all':

* detections sorted by score (stable), at most ``max_dets`` (100) kept;
* ground truths sorted with the ignored ones (``iscrowd`` or ``ignore``) last;
* for each IoU threshold ``t`` in 0.50:0.05:0.95 and each detection in score order, the best
  still-free ground truth with overlap ``>= t`` is matched (ties: the later one, as COCO); once a
  regular gt is matched the ignored ones are not looked at; a crowd gt may be matched any number of
  times, with overlap = intersection / area(detection); a detection matched to an ignored gt is
  neither a true nor a false positive.

Over all images (``accumulate``), as ``COCOeval.accumulate``: detections of all images sorted by
score, cumulative TP/FP, precision made monotone from the right and sampled at the 101 recall
thresholds 0:0.01:1 (0 past the largest recall reached). AP is the mean over thresholds and recall
points; undefined (None) when there is no non-ignored ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
"""``[T]`` COCO's IoU thresholds 0.50:0.05:0.95."""

RECALL_THRESHOLDS = np.linspace(0.0, 1.0, 101)
"""``[R]`` COCO's 101 recall points 0:0.01:1."""

MAX_DETS = 100


@dataclass(frozen=True, eq=False)
class ImageMatch:
    """Greedy matching of one image's detections against its ground truths.

    ``scores`` ``[D]`` are the kept detections' scores, highest first; ``dt_matched``/``dt_ignored``
    ``[T, D]`` say, per IoU threshold, whether each was matched and whether it matched an ignored gt;
    ``gt_ignored`` ``[G]`` marks the ignored (crowd or ``ignore``) ground truths; ``gt_matched``
    ``[T, G]`` says which ground truths a detection took.
    """

    scores: np.ndarray
    dt_matched: np.ndarray
    dt_ignored: np.ndarray
    gt_ignored: np.ndarray
    gt_matched: np.ndarray


def sort_image(
    dt_scores: np.ndarray, gt_crowd: np.ndarray, gt_ignore: np.ndarray, max_dets: int = MAX_DETS
) -> tuple[np.ndarray, np.ndarray]:
    """COCO's evaluation order of one image: ``[D']`` indices of the kept detections by score
    (stable, at most ``max_dets``) and ``[G]`` indices of the ground truths, ignored ones last."""
    dt_order = np.argsort(-dt_scores, kind="mergesort")[:max_dets]
    gt_order = np.argsort(gt_ignore | gt_crowd, kind="mergesort")
    return dt_order, gt_order


def overlaps_pairs(dt: np.ndarray, gt: np.ndarray, crowd: np.ndarray) -> np.ndarray:
    """COCO overlaps of paired rotated boxes ``[K, 5]``, ``[K, 5]``, ``crowd [K]`` -> ``[K]`` float64:
    IoU, or intersection / area(detection) where the ground truth is a crowd."""
    from models.iou import rotated_iou_pairs

    if len(dt) == 0:
        return np.zeros(0)
    iou = rotated_iou_pairs(torch.from_numpy(dt), torch.from_numpy(gt)).double().numpy()
    if crowd.any():
        area_dt = np.clip(dt[:, 2], 0, None) * np.clip(dt[:, 3], 0, None)
        area_gt = np.clip(gt[:, 2], 0, None) * np.clip(gt[:, 3], 0, None)
        # IoU = I / (A + B - I)  =>  I = IoU (A + B) / (1 + IoU)
        inter = iou * (area_dt + area_gt) / (1.0 + iou)
        with np.errstate(divide="ignore", invalid="ignore"):
            over_dt = np.where(area_dt > 0, inter / area_dt, 0.0)
        iou = np.where(crowd, over_dt, iou)
    return iou


def overlaps(dt: np.ndarray, gt: np.ndarray, gt_crowd: np.ndarray) -> np.ndarray:
    """COCO overlaps of every pair: ``[D, 5]`` x ``[G, 5]``, ``gt_crowd [G]`` -> ``[D, G]``."""
    d_grid, g_grid = np.meshgrid(np.arange(len(dt)), np.arange(len(gt)), indexing="ij")
    d, g = d_grid.reshape(-1), g_grid.reshape(-1)
    return overlaps_pairs(dt[d], gt[g], gt_crowd[g]).reshape(len(dt), len(gt))


def match(
    ious: np.ndarray,
    scores: np.ndarray,
    gt_crowd: np.ndarray,
    gt_ignored: np.ndarray,
    iou_thresholds: np.ndarray = IOU_THRESHOLDS,
) -> ImageMatch:
    """Greedy matching of one image already in COCO's order (``sort_image``).

    Args:
        ious: ``[D, G]`` overlaps (``overlaps``) of the detections, by score, with the ground truths,
            ignored ones last.
        scores: ``[D]`` the detections' scores, highest first.
        gt_crowd, gt_ignored: ``[G]`` bool; every crowd gt is also ignored.
        iou_thresholds: ``[T]``.
    """
    n_t, (n_d, n_g) = len(iou_thresholds), ious.shape
    n_reg = int(np.count_nonzero(~gt_ignored))
    dt_matched = np.zeros((n_t, n_d), dtype=bool)
    dt_ignored = np.zeros((n_t, n_d), dtype=bool)
    gt_taken = np.zeros((n_t, n_g), dtype=bool)
    if n_d and n_g:
        thr = np.minimum(iou_thresholds, 1 - 1e-10)[:, None]  # [T, 1]
        reachable = ious.max(axis=1) >= thr.min()
        for d in np.flatnonzero(reachable):
            row = ious[d]  # [G]
            ok = (row >= thr) & ~(gt_taken & ~gt_crowd)  # [T, G]
            cand = np.where(ok, row, -1.0)
            m = _last_argmax(cand[:, :n_reg], ok[:, :n_reg], 0)
            if n_reg < n_g:
                m = np.where(m >= 0, m, _last_argmax(cand[:, n_reg:], ok[:, n_reg:], n_reg))  # [T]
            hit = m >= 0
            if not hit.any():
                continue
            t_hit, g_hit = np.flatnonzero(hit), m[hit]
            dt_matched[t_hit, d] = True
            dt_ignored[t_hit, d] = gt_ignored[g_hit]
            gt_taken[t_hit, g_hit] = True
    return ImageMatch(scores, dt_matched, dt_ignored, gt_ignored, gt_taken)


def match_image(
    dt_boxes: np.ndarray,
    dt_scores: np.ndarray,
    gt_boxes: np.ndarray,
    gt_crowd: np.ndarray,
    gt_ignore: np.ndarray,
    iou_thresholds: np.ndarray = IOU_THRESHOLDS,
    max_dets: int = MAX_DETS,
) -> ImageMatch:
    """Sort, overlap and match one image (see the module docstring).

    Args:
        dt_boxes: ``[D, 5]`` detections ``[cx, cy, w, h, deg]``, any order.
        dt_scores: ``[D]`` their scores.
        gt_boxes: ``[G, 5]`` ground truths.
        gt_crowd, gt_ignore: ``[G]`` bool flags; a crowd gt is also ignored.
        iou_thresholds: ``[T]``.
        max_dets: detections kept per image, by score.
    """
    dt_order, gt_order = sort_image(dt_scores, gt_crowd, gt_ignore, max_dets)
    crowd = gt_crowd[gt_order]
    ious = overlaps(dt_boxes[dt_order], gt_boxes[gt_order], crowd)
    return match(ious, dt_scores[dt_order], crowd, (gt_ignore | gt_crowd)[gt_order], iou_thresholds)


def _last_argmax(values: np.ndarray, ok: np.ndarray, offset: int) -> np.ndarray:
    """Per row of ``[T, K]``: column (+offset) of the last maximum among ``ok`` entries, else -1."""
    if values.shape[1] == 0:
        return np.full(values.shape[0], -1)
    k = values.shape[1]
    idx = k - 1 - np.argmax(values[:, ::-1], axis=1)
    return np.where(ok.any(axis=1), idx + offset, -1)


@dataclass(frozen=True, eq=False)
class Accumulated:
    """COCO's accumulated curves: ``precision [T, R]`` (-1 where undefined), ``recall [T]`` (the
    largest recall reached, -1 where undefined) and ``num_gt`` non-ignored ground truths."""

    precision: np.ndarray
    recall: np.ndarray
    num_gt: int


def accumulate(
    matches: list[ImageMatch],
    iou_thresholds: np.ndarray = IOU_THRESHOLDS,
    recall_thresholds: np.ndarray = RECALL_THRESHOLDS,
) -> Accumulated:
    """COCO's accumulate over images given in evaluation order (sorted image ids, as COCO)."""
    n_t, n_r = len(iou_thresholds), len(recall_thresholds)
    num_gt = sum(int(np.count_nonzero(~m.gt_ignored)) for m in matches)
    precision = -np.ones((n_t, n_r))
    recall = -np.ones(n_t)
    if num_gt == 0:
        return Accumulated(precision, recall, 0)
    scores = np.concatenate([m.scores for m in matches]) if matches else np.zeros(0)
    order = np.argsort(-scores, kind="mergesort")
    dtm = np.concatenate([m.dt_matched for m in matches], axis=1)[:, order]
    dtig = np.concatenate([m.dt_ignored for m in matches], axis=1)[:, order]
    tp = np.cumsum(dtm & ~dtig, axis=1, dtype=np.float64)
    fp = np.cumsum(~dtm & ~dtig, axis=1, dtype=np.float64)
    n_d = tp.shape[1]
    if n_d == 0:
        precision[:] = 0.0
        recall[:] = 0.0
        return Accumulated(precision, recall, num_gt)
    rc = tp / num_gt
    pr = tp / (tp + fp + np.spacing(1))
    pr = np.maximum.accumulate(pr[:, ::-1], axis=1)[:, ::-1]  # monotone from the right
    recall = rc[:, -1].copy()
    for t in range(n_t):
        inds = np.searchsorted(rc[t], recall_thresholds, side="left")
        precision[t] = np.where(inds < n_d, pr[t, np.minimum(inds, n_d - 1)], 0.0)
    return Accumulated(precision, recall, num_gt)


def average_precision(precision: np.ndarray) -> float | None:
    """Mean of the defined entries of a COCO precision array (None if none is defined)."""
    defined = precision[precision > -1]
    return float(defined.mean()) if defined.size else None
