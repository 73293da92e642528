"""Raw network outputs <-> rotated boxes, the thesis's equation 2 with angle range ``r = 2*pi``.

For level ``k`` with stride ``s``, cell ``(c_x, c_y)`` and anchor ``(w_a, h_a)`` (input pixels)::

    cx = (sigmoid(tx) + c_x) * s          w = w_a * exp(tw)
    cy = (sigmoid(ty) + c_y) * s          h = h_a * exp(th)
    angle = sigmoid(t_angle) * 2*pi - pi  (radians; reported in degrees, normalised to [-90, 90))
    score = sigmoid(t_conf)

``decode_outputs`` does this for every cell and anchor; ``encode`` is its inverse for ground-truth
boxes (used by the loss); ``assign`` picks the level, anchor and cell responsible for each box
(``assign_by_ratio`` several of them); ``decode_slots`` decodes the predictions at those slots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from models.anchors import shape_iou
from models.boxes import normalize_angle

ANGLE_RANGE = 2 * math.pi
"""``r`` of equation 2: the decoded angle spans ``[-r/2, r/2)`` radians."""

MAX_LOG_SCALE = 8.0
"""``tw, th`` are clamped to this before ``exp`` so that a wild output cannot overflow."""


def _grid(h: int, w: int, device: torch.device, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    gy, gx = torch.meshgrid(
        torch.arange(h, device=device, dtype=dtype),
        torch.arange(w, device=device, dtype=dtype),
        indexing="ij",
    )
    return gx, gy  # [H, W] each


def _equation_2(raw: Tensor, gx: Tensor, gy: Tensor, stride: Tensor | int, wh_a: Tensor) -> list[Tensor]:
    """``[cx, cy, w, h, deg]`` from ``raw [..., >=5]``; cells, strides and anchor sizes ``[..., 2]``
    broadcast against ``raw[..., 0]``."""
    cx = (torch.sigmoid(raw[..., 0]) + gx) * stride
    cy = (torch.sigmoid(raw[..., 1]) + gy) * stride
    wh = wh_a * torch.exp(raw[..., 2:4].clamp(max=MAX_LOG_SCALE))
    angle = normalize_angle(torch.rad2deg(torch.sigmoid(raw[..., 4]) * ANGLE_RANGE - ANGLE_RANGE / 2))
    return [cx, cy, wh[..., 0], wh[..., 1], angle]


def decode_level(raw: Tensor, anchors: Tensor, stride: int) -> Tensor:
    """Decode one level: ``[B, A, H, W, 6]`` raw -> ``[B, A, H, W, 6]`` ``(cx, cy, w, h, deg, score)``.

    ``anchors`` is ``[A, 2]`` ``(w, h)`` in input pixels; centres and sizes come out in input pixels.
    """
    _, a, h, w, _ = raw.shape
    gx, gy = _grid(h, w, raw.device, raw.dtype)
    anchors = anchors.to(device=raw.device, dtype=raw.dtype).view(1, a, 1, 1, 2)
    box = _equation_2(raw, gx, gy, stride, anchors)
    return torch.stack([*box, torch.sigmoid(raw[..., 5])], dim=-1)


def decode_outputs(raw: Sequence[Tensor], anchors: Tensor, strides: Sequence[int]) -> Tensor:
    """Decode all levels: list of ``[B, A, H_k, W_k, 6]`` -> ``[B, N, 6]``, ``N = sum A*H_k*W_k``.

    Rows are ``(cx, cy, w, h, angle_deg_clockwise, score)``, positions in input pixels, ordered by
    level, then anchor, then row-major cell (the order ``flat_index`` uses).
    """
    out = [decode_level(r, anchors[k], strides[k]).flatten(1, 3) for k, r in enumerate(raw)]
    return torch.cat(out, dim=1)


@dataclass(frozen=True)
class Assignment:
    """Where each of ``n`` ground-truth boxes is predicted: all fields are ``[n]`` long tensors."""

    level: Tensor
    anchor: Tensor
    gy: Tensor
    gx: Tensor


def _cells(
    boxes: Tensor, level: Tensor, strides: Sequence[int], grid_sizes: Sequence[tuple[int, int]]
) -> tuple[Tensor, Tensor]:
    """``(gy, gx)`` ``[n]`` long: the cell of level ``level[i]`` holding box ``i``'s centre (clamped)."""
    stride = torch.tensor(list(strides), device=boxes.device, dtype=boxes.dtype)[level]
    sizes = torch.tensor(list(grid_sizes), device=boxes.device, dtype=torch.long)[level]  # [n, 2]
    gx = torch.minimum(
        torch.div(boxes[:, 0], stride, rounding_mode="floor").long().clamp(min=0), sizes[:, 1] - 1
    )
    gy = torch.minimum(
        torch.div(boxes[:, 1], stride, rounding_mode="floor").long().clamp(min=0), sizes[:, 0] - 1
    )
    return gy, gx


def assign(
    boxes: Tensor, anchors: Tensor, strides: Sequence[int], grid_sizes: Sequence[tuple[int, int]]
) -> Assignment:
    """Anchor assignment by shape: each ``[n, 5]`` box (input pixels) goes to the anchor among all
    ``3*A`` whose centred upright ``(w, h)`` box has the highest IoU with its own, at the cell of that
    anchor's level that holds its centre (clamped into the grid). ``grid_sizes[k] = (H_k, W_k)``.
    """
    n_anchors = anchors.shape[1]
    flat = anchors.reshape(-1, 2).to(boxes)
    best = shape_iou(boxes[:, 2:4], flat).argmax(dim=1)  # [n]
    level, anchor = best // n_anchors, best % n_anchors
    gy, gx = _cells(boxes, level, strides, grid_sizes)
    return Assignment(level, anchor, gy, gx)


def assign_by_ratio(
    boxes: Tensor,
    anchors: Tensor,
    strides: Sequence[int],
    grid_sizes: Sequence[tuple[int, int]],
    max_ratio: float,
) -> tuple[Assignment, Tensor]:
    """Several anchors per box: every anchor (of all ``3*A``) whose sides are within ``max_ratio`` of
    the box's (``max(w/w_a, w_a/w, h/h_a, h_a/h) < max_ratio``), and always ``assign``'s best one, each
    at the cell of its own level holding the centre. Returns the ``[m]`` assignment and, for each of
    its slots, the index ``[m]`` of the ``[n, 5]`` box it predicts (ordered by box).
    """
    n_anchors = anchors.shape[1]
    flat = anchors.reshape(-1, 2).to(boxes)
    rel = boxes[:, None, 2:4].clamp(min=1e-3) / flat[None]  # [n, 3A, 2]
    ratio = torch.maximum(rel, 1 / rel).amax(dim=2)  # [n, 3A]
    chosen = ratio < max_ratio
    chosen[torch.arange(len(boxes), device=boxes.device), shape_iou(boxes[:, 2:4], flat).argmax(dim=1)] = True
    owner, best = chosen.nonzero(as_tuple=True)
    level, anchor = best // n_anchors, best % n_anchors
    gy, gx = _cells(boxes[owner], level, strides, grid_sizes)
    return Assignment(level, anchor, gy, gx), owner


def decode_slots(raw: Tensor, where: Assignment, anchors: Tensor, strides: Sequence[int]) -> Tensor:
    """Equation 2 for the predictions at assigned slots: raw ``[m, >=5]`` -> boxes ``[m, 5]``
    ``(cx, cy, w, h, deg)`` in input pixels (what ``decode_level`` gives at those slots)."""
    stride = torch.tensor(list(strides), device=raw.device, dtype=raw.dtype)[where.level]
    wh_a = anchors.to(raw)[where.level, where.anchor]  # [m, 2]
    box = _equation_2(raw, where.gx.to(raw.dtype), where.gy.to(raw.dtype), stride, wh_a)
    return torch.stack(box, dim=1)


def encode(boxes: Tensor, where: Assignment, anchors: Tensor, strides: Sequence[int]) -> Tensor:
    """Inverse of equation 2 for ground truth: ``[n, 5]`` boxes -> ``[n, 5]`` targets.

    Columns: ``(gx, gy)`` the centre offsets inside the cell in ``[0, 1]`` (targets of
    ``sigmoid(tx), sigmoid(ty)``), ``(gw, gh) = log(w / w_a), log(h / h_a)`` (targets of ``tw, th``),
    and ``g_angle`` in radians in ``[-pi/2, pi/2)`` (target of the decoded angle, compared modulo pi).
    """
    stride = torch.tensor(list(strides), device=boxes.device, dtype=boxes.dtype)[where.level]
    wh_a = anchors.to(boxes)[where.level, where.anchor]  # [n, 2]
    off_x = (boxes[:, 0] / stride - where.gx.to(boxes.dtype)).clamp(0.0, 1.0)
    off_y = (boxes[:, 1] / stride - where.gy.to(boxes.dtype)).clamp(0.0, 1.0)
    log_wh = torch.log(boxes[:, 2:4].clamp(min=1e-3) / wh_a)
    angle = torch.deg2rad(normalize_angle(boxes[:, 4]))
    return torch.stack([off_x, off_y, log_wh[:, 0], log_wh[:, 1], angle], dim=1)


def raw_from_targets(targets: Tensor, eps: float = 1e-6) -> Tensor:
    """The raw ``(tx, ty, tw, th, t_angle)`` ``[n, 5]`` that decode exactly to ``encode``'s targets."""
    off = targets[:, 0:2].clamp(eps, 1 - eps)
    frac = ((targets[:, 4] + ANGLE_RANGE / 2) / ANGLE_RANGE).clamp(eps, 1 - eps)
    return torch.stack(
        [torch.logit(off[:, 0]), torch.logit(off[:, 1]), targets[:, 2], targets[:, 3], torch.logit(frac)], 1
    )
