"""Orientation-aware non-maximum suppression (ONMS), the thesis's Algorithm 1 (chapter 3).

By descending score (ties: lower index first), a box is kept unless its rotated IoU with a box
already kept is at or over the threshold. Only pairs whose bounding circles meet
(``models.rotated_iou.table_pairs``) and whose cheap IoU upper bound reaches the threshold are
considered; the greedy pass then runs in waves, each computing in one vectorised call the exact IoUs
of the boxes just kept with the boxes still undecided.
"""

from __future__ import annotations

import math

import torch

from models.boxes import BOX_DIM
from models.rotated_iou import _AREA, _nonzero, box_table, intersection_area, intersection_bound, table_pairs

_BOUND_MARGIN = 1e-4
"""Slack (in IoU) on the cheap upper bound that drops pairs which cannot reach the threshold."""


def _check_finite(name: str, values: torch.Tensor) -> None:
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
    union = ta[_AREA] + tb[_AREA] - bound
    possible = _nonzero(bound >= (threshold - _BOUND_MARGIN) * union)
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
        live = _nonzero(ready.index_select(0, first) & ~decided.index_select(0, second))
        if live.numel():
            i, j = first.index_select(0, live), second.index_select(0, live)
            # Every edge here has a positive intersection bound and both areas > 0: clip directly.
            ta, tb = table.index_select(1, i), table.index_select(1, j)
            inter = intersection_area(ta, tb)
            iou = inter / (ta[_AREA] + tb[_AREA] - inter)
            hit = j.index_select(0, _nonzero(iou >= threshold))
            suppressed[hit] = True
            decided[hit] = True
        if bool(decided.all()):
            return
        waiting = torch.bincount(
            second.index_select(0, _nonzero(~decided.index_select(0, first))), minlength=n
        )
