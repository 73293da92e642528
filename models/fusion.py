"""Weighted box fusion (WBF) of rotated boxes: one box per person from several passes or models.

Pooling the boxes of several passes (test-time augmentations, a second model) and keeping one box
per cluster with ONMS throws away what the other passes said: a box that only one pass of three
found keeps its full score, and the kept box is one pass's guess. Fusion instead averages each
cluster (Solovyev et al., "Weighted boxes fusion", 2021), on rotated boxes:

* clusters: the pooled boxes' ONMS heads (``models.onms`` at ``iou_threshold``); every other box
  joins the head it overlaps most by rotated IoU (at least ``iou_threshold``, since that head or
  another suppressed it);
* each cluster's box is the score-weighted mean of its members (``mean_boxes``): centres and sides
  directly, angles on the 180-degree circle (the doubled angle averaged as a unit vector, so 175 and
  5 degrees fuse to 0, and a box and the same box turned by 180 degrees fuse to that box). A member
  whose angle is more than 45 degrees from the head's is first written the other way round (``w``
  and ``h`` swapped, angle + 90: the same rectangle, ``align_sides``), so sides are averaged with
  sides;
* each cluster's score is the mean over the passes of each pass's best member score, a pass that saw
  nothing there counting 0: WBF's ``mean score * min(n, passes) / passes`` where each pass adds at
  most one box to a cluster, and no gain from one pass's duplicates where it adds more.

Boxes are ``[cx, cy, w, h, degrees clockwise]`` in pixels (``models.boxes``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from models.boxes import BOX_DIM, normalize_angle
from models.iou import rotated_iou
from models.nms import onms

_SIDE_SWAP_DEG = 45.0
"""A member more than this many degrees from its reference is written with ``w`` and ``h`` swapped."""


@dataclass(frozen=True)
class FusedBoxes:
    """What ``fuse_boxes`` returns, highest score first.

    Attributes:
        boxes: ``[K, 5]`` float64 fused boxes ``[cx, cy, w, h, degrees clockwise]``, angles in
            ``[-90, 90)``.
        scores: ``[K]`` float64 fused scores (lowered where fewer passes than exist saw the person).
        passes: ``[K]`` int64, how many of the passes had a box in each cluster.
        cluster: ``[N]`` int64, for each pooled input box (the passes concatenated in order) the
            index of the fused box it went into.
    """

    boxes: torch.Tensor
    scores: torch.Tensor
    passes: torch.Tensor
    cluster: torch.Tensor

    def __len__(self) -> int:
        return int(self.scores.shape[0])


def align_sides(boxes: torch.Tensor, reference_deg: torch.Tensor) -> torch.Tensor:
    """The same rectangles written with the angle nearest ``reference_deg``.

    Args:
        boxes: ``[N, 5]`` boxes ``[cx, cy, w, h, degrees clockwise]``.
        reference_deg: ``[N]`` angles (degrees) to be near.

    Returns:
        ``[N, 5]`` boxes (a new tensor) whose angle is within ``[-45, 45)`` degrees of the reference
        (not normalised): where the box's angle was farther, ``w`` and ``h`` are swapped and the angle
        turned by 90 degrees, which describes the same rectangle.
    """
    out = boxes.clone()
    offset = normalize_angle(boxes[:, 4] - reference_deg)  # [-90, 90)
    swap = (offset >= _SIDE_SWAP_DEG) | (offset < -_SIDE_SWAP_DEG)
    offset = torch.where(swap, normalize_angle(offset - 90.0), offset)
    out[swap, 2], out[swap, 3] = boxes[swap, 3], boxes[swap, 2]
    out[:, 4] = reference_deg + offset
    return out


def mean_boxes(
    boxes: torch.Tensor, weights: torch.Tensor, groups: torch.Tensor, references: torch.Tensor
) -> torch.Tensor:
    """Weighted mean box of each group, angles on the 180-degree circle.

    Args:
        boxes: ``[N, 5]`` boxes ``[cx, cy, w, h, degrees clockwise]``.
        weights: ``[N]`` non-negative weights (a group whose weights are all 0 takes its
            members' plain mean).
        groups: ``[N]`` long, the group ``0 <= g < K`` of each box.
        references: ``[K, 5]`` a box per group whose angle decides which way round (``w``/``h``)
            members are written before averaging (``align_sides``); for example its best member.

    Returns:
        ``[K, 5]`` float64 mean boxes, angles in ``[-90, 90)``. A group with no member gets its
        reference box.
    """
    if boxes.dim() != 2 or boxes.shape[1] != BOX_DIM or references.shape[-1] != BOX_DIM:
        raise ValueError(f"mean_boxes: expected [N, 5] and [K, 5] boxes, got {list(boxes.shape)}")
    work = boxes.double()
    refs = references.double()
    k = len(refs)
    ref_angle = refs[groups, 4]
    aligned = align_sides(work, ref_angle)
    w = weights.double().clamp(min=0.0) + 1e-12  # never a zero sum; all-zero groups: a plain mean
    total = torch.zeros(k, dtype=torch.float64).index_add_(0, groups, w)
    sides = torch.zeros(k, 4, dtype=torch.float64).index_add_(0, groups, w[:, None] * aligned[:, :4])
    doubled = torch.deg2rad(aligned[:, 4] - ref_angle) * 2.0  # relative to the reference: precise
    sin = torch.zeros(k, dtype=torch.float64).index_add_(0, groups, w * torch.sin(doubled))
    cos = torch.zeros(k, dtype=torch.float64).index_add_(0, groups, w * torch.cos(doubled))
    out = refs.clone()
    seen = total > 0
    out[seen, :4] = sides[seen] / total[seen, None]
    out[seen, 4] = refs[seen, 4] + torch.rad2deg(torch.atan2(sin[seen], cos[seen])) / 2.0
    out[:, 4] = normalize_angle(out[:, 4])
    return out


@torch.no_grad()
def fuse_boxes(
    boxes: Sequence[torch.Tensor], scores: Sequence[torch.Tensor], *, iou_threshold: float = 0.55
) -> FusedBoxes:
    """Fuse the boxes of several passes over one frame into one box per person.

    Args:
        boxes: one ``[N_p, 5]`` tensor per pass, ``[cx, cy, w, h, degrees clockwise]`` in pixels
            (a pass that found nothing: ``[0, 5]``).
        scores: one ``[N_p]`` tensor per pass, scores in ``[0, 1]``.
        iou_threshold: rotated IoU from which boxes are the same person (``(0, 1]``; WBF's 0.55).

    Returns:
        ``FusedBoxes`` (``K`` fused boxes, highest score first; see the module docstring).
    """
    if len(boxes) != len(scores) or not boxes:
        raise ValueError(
            f"fuse_boxes: need as many score tensors as box tensors (>= 1), got {len(boxes)}, {len(scores)}"
        )
    if not 0.0 < iou_threshold <= 1.0:
        raise ValueError(f"fuse_boxes: iou_threshold must be in (0, 1], got {iou_threshold}")
    n_passes = len(boxes)
    pooled = torch.cat([b.reshape(-1, BOX_DIM).double() for b in boxes])
    pooled_scores = torch.cat([s.reshape(-1).double() for s in scores])
    if len(pooled) != len(pooled_scores):
        raise ValueError(f"fuse_boxes: {len(pooled)} boxes but {len(pooled_scores)} scores")
    pass_of = torch.cat([torch.full((len(b.reshape(-1, BOX_DIM)),), p) for p, b in enumerate(boxes)])
    heads = onms(pooled, pooled_scores, iou_threshold)  # [K], best first
    k = len(heads)
    cluster = torch.zeros(len(pooled), dtype=torch.int64)
    if k:
        cluster = rotated_iou(pooled[heads], pooled).argmax(dim=0)  # [N]: the head each box overlaps most
        cluster[heads] = torch.arange(k)
    fused = mean_boxes(pooled, pooled_scores, cluster, pooled[heads])
    best = torch.zeros(k * n_passes, dtype=torch.float64)  # each pass's best score in each cluster
    best.scatter_reduce_(0, cluster * n_passes + pass_of, pooled_scores, reduce="amax")
    best = best.reshape(k, n_passes)
    fused_scores = best.sum(dim=1) / n_passes
    seen = torch.zeros(k, n_passes, dtype=torch.bool)
    seen[cluster, pass_of] = True
    order = torch.sort(fused_scores, descending=True, stable=True).indices
    rank = torch.empty_like(order)
    rank[order] = torch.arange(k)
    return FusedBoxes(fused[order], fused_scores[order], seen.sum(dim=1)[order], rank[cluster])
