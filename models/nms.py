"""Orientation-aware non-maximum suppression (ONMS), the thesis's Algorithm 1 (chapter 3).

By descending score (ties: lower index first), a box is kept unless its rotated IoU with a box
already kept is at or over the threshold. Only pairs whose bounding circles meet
(``models.iou.table_pairs``) and whose cheap IoU upper bound reaches the threshold are
considered; the greedy pass then runs in waves, each computing in one vectorised call the exact IoUs
of the boxes just kept with the boxes still undecided.

CPU tensors go through a numpy float64 kernel (``_np_onms``) that also takes the ranks in blocks:
the top fifth first, then the rest, first against the boxes kept so far (in a crowd nearly every
candidate is settled there, most by cheap bounds) and then among the few survivors. Other devices
use the torch kernel (``_torch_onms``); the tests check that both give the same answer.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from models.boxes import BOX_DIM
from models.iou import (
    box_table,
    intersection_area,
    intersection_bound,
    nonzero_indices,
    np_box_table,
    np_intersection_area,
    np_intersection_bound,
    np_intersection_bounds,
    np_near_pairs,
    table_area,
    table_pairs,
)

_BOUND_MARGIN = 1e-4
"""Slack (in IoU) on the cheap upper bound that drops pairs which cannot reach the threshold."""

_FIRST_BLOCK = 64
"""The numpy kernel's first block of ranks has at least this many boxes (and at least N / 5)."""


def _check_finite(name: str, values: torch.Tensor) -> None:
    numpy_ok = values.device.type == "cpu" and values.dtype in (torch.float32, torch.float64)
    if numpy_ok and np.isfinite(values.detach().numpy()).all():  # the common case, at numpy's cost
        return
    bad = ~torch.isfinite(values)
    if values.dim() > 1:
        bad = bad.any(dim=-1)
    n_bad = int(bad.sum())
    if n_bad:
        first = int(bad.nonzero()[0, 0])
        raise ValueError(
            f"onms: {name} has {n_bad} row(s) with NaN or infinite values (first at index {first})"
        )


@torch.no_grad()
def onms(boxes: torch.Tensor, scores: torch.Tensor, iou_threshold: float) -> torch.Tensor:
    """Orientation-aware NMS (thesis Algorithm 1).

    Args:
        boxes: ``[N, 5]`` boxes ``[cx, cy, w, h, degrees clockwise]`` in pixels.
        scores: ``[N]`` confidence scores.
        iou_threshold: a box whose rotated IoU with a kept box is ``>=`` this is suppressed
            (at or below 0, only the best box is kept, as the algorithm says).

    Returns:
        ``[K]`` long tensor of the kept indices into ``boxes``, highest score first.

    Raises:
        ValueError: on shapes that do not match, or NaN/infinite boxes, scores or threshold.
    """
    if boxes.dim() != 2 or boxes.shape[1] != BOX_DIM:
        raise ValueError(f"onms: boxes must have shape [N, {BOX_DIM}], got {list(boxes.shape)}")
    if scores.dim() != 1 or scores.shape[0] != boxes.shape[0]:
        raise ValueError(
            f"onms: scores must have shape [{boxes.shape[0]}] to match boxes, got {list(scores.shape)}"
        )
    threshold = float(iou_threshold)
    if not math.isfinite(threshold):
        raise ValueError(f"onms: iou_threshold must be finite, got {iou_threshold!r}")
    if not boxes.dtype.is_floating_point:
        boxes = boxes.to(torch.get_default_dtype())
    _check_finite("boxes", boxes)
    _check_finite("scores", scores)
    n = boxes.shape[0]
    order = torch.sort(scores, descending=True, stable=True).indices
    if n <= 1 or threshold <= 0:
        return order[:1].clone() if n else order
    if boxes.device.type == "cpu":
        ranked = boxes.detach().numpy()[order.numpy()]
        return order[torch.from_numpy(~_np_onms(ranked, threshold))]
    return _torch_onms(boxes, order, threshold)


def _torch_onms(boxes: torch.Tensor, order: torch.Tensor, threshold: float) -> torch.Tensor:
    """The torch kernel (any device): ``boxes`` ``[N, 5]``, ``order`` by score -> kept indices."""
    n = boxes.shape[0]
    table = box_table(boxes.index_select(0, order))  # rank space: box r is the r-th best
    first, second = _suppressing_candidates(table, threshold)
    decided = torch.zeros(n, dtype=torch.bool, device=boxes.device)
    suppressed = torch.zeros_like(decided)
    if first.numel():
        _decide_in_waves(table, first, second, threshold, decided, suppressed)
    return order[~suppressed]


def _suppressing_candidates(table: torch.Tensor, threshold: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Pairs ``(i, j)``, ``i < j`` in rank order, whose IoU may reach ``threshold``: ``2 x [P]``.

    Two necessary conditions, cheap first: the bounding circles' lens must be large enough
    (``table_pairs``), and an upper bound of the IoU (the overlap with each other's upright bounding
    box, in each box's frame) must reach the threshold; the margin keeps rounding in the bounds from
    ever dropping a pair the exact IoU would suppress.
    """
    first, second = table_pairs(table, min_iou=threshold - _BOUND_MARGIN)
    if first.numel() == 0:
        return first, second
    ta, tb = table.index_select(1, first), table.index_select(1, second)
    bound = intersection_bound(ta, tb)
    union = table_area(ta) + table_area(tb) - bound
    possible = nonzero_indices(bound >= (threshold - _BOUND_MARGIN) * union)
    return first.index_select(0, possible), second.index_select(0, possible)


def _decide_in_waves(
    table: torch.Tensor,
    first: torch.Tensor,
    second: torch.Tensor,
    threshold: float,
    decided: torch.Tensor,
    suppressed: torch.Tensor,
) -> None:
    """Algorithm 1's greedy pass, computing only the IoUs it reads (updates ``decided``/``suppressed``).

    A box is kept once every better box that might suppress it (an edge ``first -> second``) is
    decided and no kept one does; the IoUs of a newly kept box with its undecided partners are then
    computed together for all boxes kept in the same wave. This gives exactly the sequential result,
    while boxes already suppressed are never compared.
    """
    n = table.shape[1]
    waiting = torch.bincount(second, minlength=n)  # [N] undecided better partners
    while True:
        ready = ~decided & (waiting == 0)
        decided |= ready
        live = nonzero_indices(ready.index_select(0, first) & ~decided.index_select(0, second))
        if live.numel():
            i, j = first.index_select(0, live), second.index_select(0, live)
            # Every edge here has a positive intersection bound and both areas > 0: clip directly.
            ta, tb = table.index_select(1, i), table.index_select(1, j)
            inter = intersection_area(ta, tb)
            iou = inter / (table_area(ta) + table_area(tb) - inter)
            hit = j.index_select(0, nonzero_indices(iou >= threshold))
            suppressed[hit] = True
            decided[hit] = True
        if bool(decided.all()):
            return
        waiting = torch.bincount(
            second.index_select(0, nonzero_indices(~decided.index_select(0, first))), minlength=n
        )


def _np_suppressing_pairs(
    table: np.ndarray, first: np.ndarray, second: np.ndarray, threshold: float
) -> np.ndarray:
    """Of the pairs ``(first, second)``, the positions of those whose IoU bound reaches ``threshold``."""
    ta, tb = np.take(table, first, axis=1), np.take(table, second, axis=1)
    bound = np_intersection_bound(ta, tb)
    return np.flatnonzero(bound >= (threshold - _BOUND_MARGIN) * (table_area(ta) + table_area(tb) - bound))


def _np_reach(ta: np.ndarray, tb: np.ndarray, threshold: float) -> np.ndarray:
    """Whether the IoU of paired boxes (numpy box tables ``[8, K]``) is at or over ``threshold``.

    The intersection's bounds settle most pairs; only the rest are clipped exactly.
    """
    upper, lower = np_intersection_bounds(ta, tb)
    total = table_area(ta) + table_area(tb)
    sure = lower >= threshold * (total - lower)
    open_ = ~sure & (upper >= (threshold - _BOUND_MARGIN) * (total - upper))
    index = np.flatnonzero(open_)
    if index.size:
        inter = np_intersection_area(np.take(ta, index, axis=1), np.take(tb, index, axis=1))
        sure[index] = inter >= threshold * (total[index] - inter)
    return sure


def _np_hits(table: np.ndarray, first: np.ndarray, second: np.ndarray, threshold: float) -> np.ndarray:
    """``second`` of the pairs ``(first, second)`` whose IoU is at or over ``threshold``."""
    return second[_np_reach(np.take(table, first, axis=1), np.take(table, second, axis=1), threshold)]


def _np_onms(boxes: np.ndarray, threshold: float) -> np.ndarray:
    """Algorithm 1 on ``[N, 5]`` boxes already in score order -> ``[N]`` bool, True where suppressed.

    Ranks are taken in blocks, a small first block then the rest: the boxes of a block are first
    compared with the boxes kept in earlier blocks (in a crowd most are suppressed here, each by
    one of the few kept boxes near it), and the greedy pass then runs on the block's survivors
    alone. This is exactly Algorithm 1: a box's fate depends only on the better boxes kept.
    """
    n = boxes.shape[0]
    table = np_box_table(boxes)
    suppressed = np.zeros(n, dtype=bool)
    live = table_area(table) > 0  # zero-area boxes are kept and never suppress
    kept = np.empty(0, dtype=np.int64)
    first_block = min(n, max(_FIRST_BLOCK, n // 5))
    for start, stop in ((0, first_block), (first_block, n)):
        members = np.flatnonzero(live[start:stop]) + start
        if members.size == 0:
            continue
        if kept.size:
            q, d = np_near_pairs(table, members, kept, threshold - _BOUND_MARGIN)
            if q.size:
                suppressed[_np_hits(table, d, q, threshold)] = True
                members = members[~suppressed[members]]
        if members.size > 1:
            first, second = np_near_pairs(table, members, members, threshold - _BOUND_MARGIN, after=True)
            if first.size:
                possible = _np_suppressing_pairs(table, first, second, threshold)
                _np_waves(table, first[possible], second[possible], members, threshold, suppressed)
        kept = np.concatenate([kept, members[~suppressed[members]]])
    return suppressed


def _np_waves(
    table: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    members: np.ndarray,
    threshold: float,
    suppressed: np.ndarray,
) -> None:
    """``_decide_in_waves`` over the boxes ``members`` with edges ``first -> second`` (numpy)."""
    n = table.shape[1]
    decided = np.ones(n, dtype=bool)
    decided[members] = False
    waiting = np.bincount(second, minlength=n)
    while first.size:
        ready = ~decided & (waiting == 0)
        decided |= ready
        live = np.flatnonzero(ready[first])
        if live.size:
            i, j = first[live], second[live]
            ta, tb = np.take(table, i, axis=1), np.take(table, j, axis=1)  # the bound passed: clip directly
            inter = np_intersection_area(ta, tb)
            hit = j[inter >= threshold * (table_area(ta) + table_area(tb) - inter)]
            suppressed[hit] = True
            decided[hit] = True
        open_ = ~(decided[first] | decided[second])
        first, second = first[open_], second[open_]
        waiting = np.bincount(second, minlength=n)
