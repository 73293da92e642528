"""The thesis's loss (equation 4) for the rotated YOLO, with YOLOv3-style negatives.

For each ground-truth box, the anchor (of all ``3*A``) with the best shape IoU at the cell holding its
centre is a positive (``models.decode.assign``). On positives:

* centre: ``BCE(sigmoid(tx), g_x) + BCE(sigmoid(ty), g_y)`` with ``g_x, g_y`` the in-cell offsets;
* size: ``(tw - log(w/w_a))^2 + (th - log(h/h_a))^2`` (log-space targets, as YOLOv3 and RAPiD);
* angle: ``f(mod(b_angle - g_angle - pi/2, pi) - pi/2)`` with ``b_angle`` decoded by equation 2 and
  ``f`` L1 or smooth L1 - periodic in pi, so a box and the same box turned by 180 degrees cost the same;
* confidence: ``BCE(sigmoid(t_conf), 1)``.

Two options depart from the thesis (both off by default): ``anchor_ratio`` makes every anchor whose
sides are within that ratio of the box's a positive too (YOLOv5's rule; ``decode.assign_by_ratio``),
so that each person trains several predictions and levels; ``conf_target="iou"`` makes a positive's
confidence target the rotated IoU of its own decoded box with the ground truth (detached) instead
of 1, so that scores rank the better-fitted of overlapping candidates first, which is what ONMS keeps.

Every other prediction is a negative, ``BCE(sigmoid(t_conf), 0)``, unless its decoded box has rotated
IoU above ``ignore_iou`` with some ground truth of its image (the ignore band). A target tensor may
have a sixth column, an ignore flag: flagged boxes (crowds, ignored or unsure pseudo-labels) are never
positives and only take part in that overlap test, so the network is taught neither to find nor to
miss them. Each term is summed over the batch and divided by the batch size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from models.decode import Assignment, assign, assign_by_ratio, decode_level, decode_slots, encode
from models.iou import rotated_iou, rotated_iou_pairs

ANGLE_LOSSES = ("l1", "smooth_l1")
CONF_TARGETS = ("one", "iou")


def periodic_angle_error(pred_rad: Tensor, target_rad: Tensor) -> Tensor:
    """``mod(pred - target - pi/2, pi) - pi/2``: the signed angle error in ``[-pi/2, pi/2)`` radians."""
    return torch.remainder(pred_rad - target_rad - math.pi / 2, math.pi) - math.pi / 2


class RotatedYoloLoss(nn.Module):
    """Loss of ``RotatedYolo``'s raw outputs against rotated ground-truth boxes.

    Args:
        anchors: ``[3, A, 2]`` anchor ``(w, h)`` in input pixels (``model.anchors``).
        strides: the three levels' strides (``model.strides``).
        ignore_iou: predictions whose decoded box overlaps a ground truth by more than this are
            neither positives nor negatives.
        angle_loss: ``"smooth_l1"`` (``beta`` radians) or ``"l1"``.
        weights: multipliers of the terms ``xy, wh, angle, conf_pos, conf_neg``.
        anchor_ratio: None (the thesis: one anchor per box) or the side ratio under which every
            anchor is a positive for a box.
        conf_target: ``"one"`` (the thesis) or ``"iou"`` (a positive's target is its box's IoU).

    ``forward(raw, targets)``: ``raw`` is the model's list of ``[B, A, H_k, W_k, 6]``; ``targets`` is a
    list of ``B`` tensors ``[n_i, 5]`` ``[cx, cy, w, h, deg]`` in input pixels (of the letterboxed
    network input; boxes with a side <= 1 pixel are dropped). Returns the scalar loss and a dict of
    floats: the five terms, ``n_pos`` and ``n_ignored``.
    """

    anchors: Tensor

    def __init__(
        self,
        anchors: Tensor,
        strides: Sequence[int],
        *,
        ignore_iou: float = 0.6,
        angle_loss: str = "smooth_l1",
        beta: float = 0.1,
        xy_weight: float = 1.0,
        wh_weight: float = 1.0,
        angle_weight: float = 1.0,
        conf_pos_weight: float = 1.0,
        conf_neg_weight: float = 1.0,
        anchor_ratio: float | None = None,
        conf_target: str = "one",
    ) -> None:
        super().__init__()
        if angle_loss not in ANGLE_LOSSES:
            raise ValueError(f"angle_loss must be one of {ANGLE_LOSSES}, got {angle_loss!r}")
        if conf_target not in CONF_TARGETS:
            raise ValueError(f"conf_target must be one of {CONF_TARGETS}, got {conf_target!r}")
        if anchor_ratio is not None and not anchor_ratio > 1:
            raise ValueError(f"anchor_ratio must be over 1 (or None), got {anchor_ratio}")
        self.anchor_ratio = anchor_ratio
        self.conf_target = conf_target
        self.register_buffer("anchors", anchors.detach().clone().float())
        self.strides = tuple(int(s) for s in strides)
        self.ignore_iou = ignore_iou
        self.angle_loss = angle_loss
        self.beta = beta
        self.term_weights = {
            "xy": xy_weight,
            "wh": wh_weight,
            "angle": angle_weight,
            "conf_pos": conf_pos_weight,
            "conf_neg": conf_neg_weight,
        }

    def _angle_term(self, err: Tensor) -> Tensor:
        if self.angle_loss == "l1":
            return err.abs()
        return F.smooth_l1_loss(err, torch.zeros_like(err), beta=self.beta, reduction="none")

    def forward(self, raw: Sequence[Tensor], targets: Sequence[Tensor]) -> tuple[Tensor, dict[str, float]]:
        batch = raw[0].shape[0]
        if len(targets) != batch:
            raise ValueError(f"{len(targets)} target tensors for a batch of {batch}")
        grid_sizes = [(int(r.shape[2]), int(r.shape[3])) for r in raw]
        n_anchors = raw[0].shape[1]
        device, dtype = raw[0].device, raw[0].dtype
        rows = [t.to(device=device, dtype=dtype) for t in targets]
        rows = [r.reshape(-1, r.shape[-1] if r.ndim == 2 and r.shape[-1] == 6 else 5) for r in rows]
        rows = [r[(r[:, 2] > 1) & (r[:, 3] > 1)] for r in rows]
        flagged = [
            r[:, 5] > 0.5 if r.shape[1] == 6 else torch.zeros(len(r), dtype=torch.bool, device=device)
            for r in rows
        ]
        gts = [r[~f, :5] for r, f in zip(rows, flagged, strict=True)]
        only_ignore = [r[f, :5] for r, f in zip(rows, flagged, strict=True)]

        # positives: one slot per ground truth, the last box wins where two share a slot
        pos_masks = [torch.zeros(r.shape[:4], dtype=torch.bool, device=device) for r in raw]
        terms = {name: raw[0].new_zeros(()) for name in self.term_weights}
        n_pos = 0
        all_boxes = torch.cat(gts) if gts else raw[0].new_zeros(0, 5)
        image = torch.cat(
            [torch.full((len(g),), i, device=device, dtype=torch.long) for i, g in enumerate(gts)]
        )
        if len(all_boxes):
            if self.anchor_ratio is None:
                where = assign(all_boxes, self.anchors, self.strides, grid_sizes)
            else:
                where, owner = assign_by_ratio(
                    all_boxes, self.anchors, self.strides, grid_sizes, self.anchor_ratio
                )
                all_boxes, image = all_boxes[owner], image[owner]
            target = encode(all_boxes, where, self.anchors, self.strides)
            for k, r in enumerate(raw):
                sel = torch.nonzero(where.level == k).squeeze(1)
                if not len(sel):
                    continue
                h, w = grid_sizes[k]
                key = ((image[sel] * n_anchors + where.anchor[sel]) * h + where.gy[sel]) * w + where.gx[sel]
                unique, inverse = torch.unique(key, return_inverse=True)
                order = torch.arange(len(sel), device=device)
                last = torch.full((len(unique),), -1, device=device, dtype=torch.long)
                sel = sel[last.scatter_reduce(0, inverse, order, reduce="amax")]
                b, a, gy, gx = image[sel], where.anchor[sel], where.gy[sel], where.gx[sel]
                pred = r[b, a, gy, gx]  # [n, 6]
                tgt = target[sel]
                pos_masks[k][b, a, gy, gx] = True
                n_pos += len(sel)
                terms["xy"] = terms["xy"] + F.binary_cross_entropy_with_logits(
                    pred[:, 0:2], tgt[:, 0:2], reduction="sum"
                )
                terms["wh"] = terms["wh"] + ((pred[:, 2:4] - tgt[:, 2:4]) ** 2).sum()
                b_angle = torch.sigmoid(pred[:, 4]) * (2 * math.pi) - math.pi
                terms["angle"] = (
                    terms["angle"] + self._angle_term(periodic_angle_error(b_angle, tgt[:, 4])).sum()
                )
                conf_target = torch.ones_like(pred[:, 5])
                if self.conf_target == "iou":
                    with torch.no_grad():
                        slots = Assignment(where.level[sel], a, gy, gx)
                        fitted = decode_slots(pred.detach(), slots, self.anchors, self.strides)
                        conf_target = rotated_iou_pairs(fitted, all_boxes[sel]).clamp(0.0, 1.0)
                terms["conf_pos"] = terms["conf_pos"] + F.binary_cross_entropy_with_logits(
                    pred[:, 5], conf_target, reduction="sum"
                )

        n_ignored = 0
        for k, r in enumerate(raw):
            negative = ~pos_masks[k]
            with torch.no_grad():
                decoded = decode_level(r.detach(), self.anchors[k], self.strides[k])  # [B, A, H, W, 6]
                for i, (people, unsure) in enumerate(zip(gts, only_ignore, strict=True)):
                    g = torch.cat([people, unsure]) if len(unsure) else people
                    if not len(g):
                        continue
                    boxes = decoded[i, ..., :5].reshape(-1, 5)
                    best = rotated_iou(boxes, g).amax(dim=1).view(negative.shape[1:])
                    ignore = (best > self.ignore_iou) & negative[i]
                    n_ignored += int(ignore.sum())
                    negative[i] &= ~ignore
            conf = r[..., 5][negative]
            terms["conf_neg"] = terms["conf_neg"] + F.binary_cross_entropy_with_logits(
                conf, torch.zeros_like(conf), reduction="sum"
            )

        total = raw[0].new_zeros(())
        for name, value in terms.items():
            terms[name] = value / batch
            total = total + self.term_weights[name] * terms[name]
        info = {name: float(value.detach()) for name, value in terms.items()}
        info["n_pos"] = float(n_pos)
        info["n_ignored"] = float(n_ignored)
        return total, info
