"""Box merging after ONMS: each kept box refitted as the weighted mean of the candidates it suppressed.

ONMS (``models.nms``, the thesis's Algorithm 1) keeps the best-scoring box of each cluster and
drops the rest, although the dropped candidates, from neighbouring cells, anchors and levels, carry
independent estimates of the same person. Averaging them (YOLOv5's "merge NMS", weighted boxes
fusion) tightens the fit without changing which people are found: the kept set, its order and its
scores stay ONMS's, so counts do not change; only the boxes move. On the rendered test set (200
frames) this raised the shipped model's AP50 from 0.775 to 0.791 and AP75 from 0.099 to 0.133.

A candidate joins the kept box it overlaps most (rotated IoU), if that IoU is at least the ONMS
threshold; its weight is ``score * IoU``. Centres and sizes are averaged directly; angles on the
doubled-angle circle (a box's angle is periodic in 180 degrees), so that -89 and 89 degrees average
to 90, not 0. Candidates that overlap no kept box enough leave it alone.

``suppress`` is the whole step after decoding, shared by ``Detector`` and the evaluation's
``predict``: score floor, the best candidates, ONMS, and the merging.
"""

from __future__ import annotations

import torch

from models.boxes import normalize_angle, snap_to_radial
from models.iou import rotated_iou
from models.nms import onms
from models.preprocess import Letterbox


@torch.no_grad()
def merge_boxes(
    boxes: torch.Tensor, scores: torch.Tensor, keep: torch.Tensor, iou_threshold: float
) -> torch.Tensor:
    """The kept boxes refitted to their clusters.

    Args:
        boxes: ``[N, 5]`` candidates ``[cx, cy, w, h, degrees clockwise]`` (pixels), ONMS's input.
        scores: ``[N]`` their confidences.
        keep: ``[K]`` long indices of the boxes ONMS kept (``models.nms.onms``'s output).
        iou_threshold: a candidate takes part when its IoU with its kept box is at least this.

    Returns:
        ``[K, 5]`` boxes in ``boxes``' dtype, in ``keep``'s order; a kept box with no other candidate
        comes back unchanged.
    """
    if len(keep) == 0 or len(boxes) == len(keep):
        return boxes[keep].clone()
    work = boxes.double()
    iou = rotated_iou(work[keep], work)  # [K, N]
    best, owner = iou.max(dim=0)  # each candidate's closest kept box
    k = torch.arange(len(keep), device=boxes.device)
    weight = torch.zeros_like(iou)
    joins = best >= iou_threshold
    weight[owner[joins], joins.nonzero().squeeze(1)] = scores.double()[joins] * best[joins]
    weight[k, keep] = scores.double()[keep].clamp(min=1e-12)  # a kept box counts fully; never a zero sum
    total = weight.sum(dim=1, keepdim=True)
    merged = torch.empty(len(keep), 5, dtype=torch.float64, device=boxes.device)
    merged[:, :4] = weight @ work[:, :4] / total
    doubled = torch.deg2rad(work[:, 4]) * 2
    merged[:, 4] = torch.rad2deg(torch.atan2(weight @ torch.sin(doubled), weight @ torch.cos(doubled)) / 2)
    merged[:, 4] = normalize_angle(merged[:, 4])
    return merged.to(boxes.dtype)


def suppress(
    rows: torch.Tensor,
    *,
    min_score: float,
    max_candidates: int,
    iou_threshold: float,
    merge: bool = True,
    radial: Letterbox | None = None,
) -> torch.Tensor:
    """The people among one frame's decoded rows: ``[N, 6]`` ``(cx, cy, w, h, deg, score)`` ->
    ``[K, 6]``, highest score first. Rows under ``min_score`` are dropped and at most
    ``max_candidates`` (the best) enter ONMS; with ``radial`` (the frame's letterbox), boxes away
    from the disc centre take the radial angle first (``models.boxes.snap_to_radial``); with
    ``merge``, the kept boxes are refitted (``merge_boxes``)."""
    rows = rows[rows[:, 5] >= min_score]
    if len(rows) > max_candidates:
        rows = rows[torch.topk(rows[:, 5], max_candidates).indices]
    if radial is not None:
        rows = snap_to_radial(rows, *radial.centre, radial.disc_radius)
    keep = onms(rows[:, :5], rows[:, 5], iou_threshold)
    if not merge:
        return rows[keep]
    kept = rows[keep]
    kept[:, :5] = merge_boxes(rows[:, :5], rows[:, 5], keep, iou_threshold)
    return kept
