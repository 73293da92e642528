"""Exact intersection over union of rotated rectangles, vectorised in torch.

Boxes are ``[cx, cy, w, h, degrees clockwise]`` in pixels (see ``models.boxes``). The intersection
of two rectangles is found by Sutherland-Hodgman clipping of the second box's corners by the four
half-planes of the first, in the first box's frame (where it is upright at the origin, so the four
half-planes are ``|x| <= w/2``, ``|y| <= h/2``), on every pair at once, with 8 vertex slots per
polygon (the intersection of two convex quadrilaterals has at most 8 vertices); the area then
follows from the shoelace formula. Working in the first box's frame also keeps float32 precise far
from the image origin.

Work is skipped where it cannot matter: pairs whose bounding circles are apart (centre distance >
``r_a + r_b``) are never gathered, and of the rest those with a separating axis are never clipped.

Zero-area boxes (a side <= 0) have IoU 0 with everything, never NaN.

The building blocks (``box_table``, ``table_pairs``, ``intersection_bound``, ``intersection_area``, ``table_iou``) are
shared with ``models.nms``: a box table holds what the pair computations need per box, computed
once per box rather than once per pair.

Two kernels sit behind the public ops: the torch one above (any device, in the promoted dtype) and
a numpy float64 one (``np_*``) for CPU tensors, where torch's per-call overhead (5-10 us against
numpy's ~1 us) dominates at the sizes of NMS and evaluation. The numpy kernel computes the
intersection area by Green's theorem over clipped edges instead of clipping polygons (fixed-size
arithmetic, no scatter), finds candidate pairs with a uniform grid, and settles most ONMS pairs
with an upper and a lower bound of the intersection. The tests check that the kernels agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import torch

from models.boxes import BOX_DIM

_Table = TypeVar("_Table", torch.Tensor, np.ndarray)

_MAX_VERTICES = 8
"""The intersection of two convex quadrilaterals has at most 8 vertices."""

_DENSE_CHUNK = 1 << 22
"""At most this many pairs go through ``rotated_iou``'s pre-filter at once."""

# Rows of a box table.
_CX, _CY, _HW, _HH, _COS, _SIN, _AREA, _RADIUS = range(8)


def nonzero_indices(mask: torch.Tensor) -> torch.Tensor:
    """Indices of the true entries of a 1-D bool tensor -> ``[P]`` long (numpy's is far faster on CPU)."""
    if mask.device.type == "cpu":
        return torch.from_numpy(np.flatnonzero(mask.numpy()))
    return mask.nonzero().squeeze(1)


def table_area(table: _Table) -> _Table:
    """The areas of a box table's boxes (torch or numpy table: its area row), ``[N]``."""
    return table[_AREA]


def _repeat(values: torch.Tensor, counts: torch.Tensor) -> torch.Tensor:
    """``values[k]`` repeated ``counts[k]`` times, 1-D (numpy's is far faster on CPU)."""
    if values.device.type == "cpu":
        return torch.from_numpy(np.repeat(values.detach().numpy(), counts.numpy()))
    return values.repeat_interleave(counts)


def _check_boxes(name: str, boxes: torch.Tensor) -> None:
    if boxes.dim() != 2 or boxes.shape[1] != BOX_DIM:
        raise ValueError(f"{name}: expected boxes of shape [N, {BOX_DIM}], got {list(boxes.shape)}")


def _as_float(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    dtype = torch.promote_types(a.dtype, b.dtype)
    if not dtype.is_floating_point:
        dtype = torch.get_default_dtype()
    return a.to(dtype), b.to(dtype)


def box_table(boxes: torch.Tensor) -> torch.Tensor:
    """Per-box quantities of ``[N, 5]`` boxes -> ``[8, N]``, same dtype (one contiguous row each).

    Rows: ``cx, cy, w/2, h/2, cos(angle), sin(angle), area, bounding radius``; a box with a side
    <= 0 has area 0 (and is never compared).
    """
    cx, cy, w, h, angle = boxes.unbind(1)
    rad = torch.deg2rad(angle)
    area = w.clamp(min=0) * h.clamp(min=0)
    return torch.stack(
        [cx, cy, 0.5 * w, 0.5 * h, torch.cos(rad), torch.sin(rad), area, 0.5 * torch.hypot(w, h)]
    )


def _relative(ta: torch.Tensor, tb: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """``b``'s centre ``(ux, uy)`` in ``a``'s frame and the ``cos, sin`` of its relative turn: 4 x ``[K]``."""
    dx, dy = tb[_CX] - ta[_CX], tb[_CY] - ta[_CY]
    cos_a, sin_a, cos_b, sin_b = ta[_COS], ta[_SIN], tb[_COS], tb[_SIN]
    # Undo a's clockwise turn (box_corners turns by x' = x cos - y sin, y' = x sin + y cos).
    ux = dx * cos_a + dy * sin_a
    uy = dy * cos_a - dx * sin_a
    return ux, uy, cos_b * cos_a + sin_b * sin_a, sin_b * cos_a - cos_b * sin_a


def _overlap_1d(u: torch.Tensor, e: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """Length of ``[u - e, u + e]`` within ``[-h, h]`` (all ``[K]``, ``e, h >= 0``)."""
    return torch.minimum(h + e - u.abs(), 2 * torch.minimum(h, e)).clamp(min=0)


def intersection_bound(ta: torch.Tensor, tb: torch.Tensor) -> torch.Tensor:
    """An upper bound of the intersection area of paired boxes, from box tables ``[8, K] x2 -> [K]``.

    The intersection lies inside ``a`` and inside the upright (in ``a``'s frame) box around ``b``,
    and the other way round; the smaller overlap bounds it. It is 0 exactly when the boxes have a
    separating axis (two rectangles need only their four side directions).
    """
    ux, uy, cos, sin = _relative(ta, tb)
    return torch.minimum(*_containments(ta, tb, ux, uy, cos.abs(), sin.abs(), _overlap_1d))


def _containments(
    ta: _Table,
    tb: _Table,
    ux: _Table,
    uy: _Table,
    cos: _Table,
    sin: _Table,
    overlap: Callable[[_Table, _Table, _Table], _Table],
) -> tuple[_Table, _Table]:
    """Both kernels' bound: the overlap of ``a`` with the upright box around ``b`` in ``a``'s frame,
    and the other way round (``ux, uy``: b's centre in a's frame; ``cos, sin``: the relative turn's,
    absolute values). ``overlap`` is the kernel's :func:`_overlap_1d`."""
    hwa, hha, hwb, hhb = ta[_HW], ta[_HH], tb[_HW], tb[_HH]
    in_a = overlap(ux, hwb * cos + hhb * sin, hwa) * overlap(uy, hwb * sin + hhb * cos, hha)
    # a's centre in b's frame (the relative turn's |cos|, |sin| are the same both ways).
    dx, dy = ta[_CX] - tb[_CX], ta[_CY] - tb[_CY]
    vx = dx * tb[_COS] + dy * tb[_SIN]
    vy = dy * tb[_COS] - dx * tb[_SIN]
    in_b = overlap(vx, hwa * cos + hha * sin, hwb) * overlap(vy, hwa * sin + hha * cos, hhb)
    return in_a, in_b


def _clip_axis(
    x: torch.Tensor, y: torch.Tensor, sign: float, limit: torch.Tensor, fill: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """One Sutherland-Hodgman step against an axis-parallel line: keep where ``sign * x <= limit``.

    A polygon is 8 vertex slots read cyclically, plus a 9th that repeats the first (so the next
    vertex of slot ``s`` is slot ``s + 1``). Repeated consecutive vertices are allowed (the slots
    after the last distinct vertex repeat it), so no per-polygon count or mask is carried and an
    empty polygon is copies of one point.

    Args:
        x, y: ``[K, 9]`` vertex coordinates (``x`` is the clipped axis).
        sign: +1 or -1, which side of the line is kept.
        limit: ``[K, 1]`` the line's distance from the origin (>= 0).
        fill: ``[1, 9]`` long ``0..7, 0``.

    Returns:
        The clipped ``x, y`` (``[K, 9]``, same layout).
    """
    d = x - limit if sign > 0 else -x - limit  # [K, 9] inside where <= 0
    inside9 = d <= 0
    inside = inside9[:, :-1]
    crossing = inside != inside9[:, 1:]
    here_x, here_y, next_y = x[:, :-1], y[:, :-1], y[:, 1:]
    # Of a run of repeated vertices only the last is kept, so repeats never pile up.
    keep = inside & ((here_x != x[:, 1:]) | (here_y != next_y))
    # Where the edge crosses the line, d and d_next have opposite signs, so t lies in [0, 1]: the new
    # vertex stays on the edge however close to parallel it is. Elsewhere t is unused.
    t = d[:, :-1] / (d[:, :-1] - d[:, 1:])
    cand_x = torch.stack([here_x, (sign * limit).expand_as(here_x)], dim=2).flatten(1)  # [K, 16]
    cand_y = torch.stack([here_y, here_y + t * (next_y - here_y)], dim=2).flatten(1)
    # Each input vertex yields up to two outputs, in order: itself (if inside), the crossing (if any).
    selected = torch.stack([keep, crossing], dim=2).flatten(1)  # [K, 16]
    rank = selected.cumsum(1)
    # The selected candidates go, in order, to the first slots; the rest to a spare slot 8 (and so
    # would a 9th vertex, which only rounding noise on degenerate input can make).
    target = (rank - 1).clamp_(0, _MAX_VERTICES).masked_fill_(~selected, _MAX_VERTICES)
    out_x = cand_x.new_zeros(x.shape[0], _MAX_VERTICES + 1).scatter_(1, target, cand_x)
    out_y = cand_y.new_zeros(x.shape[0], _MAX_VERTICES + 1).scatter_(1, target, cand_y)
    # Slots past the last vertex repeat it (an empty polygon becomes copies of the origin); the 9th
    # slot repeats the first.
    source = torch.minimum(fill, (rank[:, -1:] - 1).clamp(min=0))
    return out_x.gather(1, source), out_y.gather(1, source)


_CORNER_X = (-1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0, -1.0, -1.0)
_CORNER_Y = (-1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0)
"""An upright box's corners in ``box_corners``' order, the last repeated to fill 8 slots, then the
first again."""


def intersection_area(ta: torch.Tensor, tb: torch.Tensor) -> torch.Tensor:
    """Exact intersection area of paired boxes, from box tables ``[8, K] x2 -> [K]`` (square pixels).

    ``b``'s corners are clipped in ``a``'s frame, where ``a`` is upright at the origin.
    """
    ux, uy, cos, sin = _relative(ta, tb)
    corner_x = torch.tensor(_CORNER_X, dtype=ta.dtype, device=ta.device)
    corner_y = torch.tensor(_CORNER_Y, dtype=ta.dtype, device=ta.device)
    sx = tb[_HW].unsqueeze(1) * corner_x  # [K, 9]
    sy = tb[_HH].unsqueeze(1) * corner_y
    cos, sin = cos.unsqueeze(1), sin.unsqueeze(1)
    x = ux.unsqueeze(1) + sx * cos - sy * sin
    y = uy.unsqueeze(1) + sx * sin + sy * cos
    fill = torch.tensor([*range(_MAX_VERTICES), 0], device=ta.device).unsqueeze(0)
    half_w, half_h = ta[_HW].unsqueeze(1), ta[_HH].unsqueeze(1)
    x, y = _clip_axis(x, y, 1.0, half_w, fill)
    x, y = _clip_axis(x, y, -1.0, half_w, fill)
    y, x = _clip_axis(y, x, 1.0, half_h, fill)
    y, x = _clip_axis(y, x, -1.0, half_h, fill)
    twice_area = (x[:, :-1] * y[:, 1:] - x[:, 1:] * y[:, :-1]).sum(1)
    return (0.5 * twice_area).clamp(min=0)


def table_iou(ta: torch.Tensor, tb: torch.Tensor) -> torch.Tensor:
    """Exact IoU of paired boxes from box tables ``[8, K] x2 -> [K]`` in ``[0, 1]``.

    Pairs with a zero-area box or a separating axis are 0 without being clipped.
    """
    iou = ta.new_zeros(ta.shape[1])
    area_a, area_b = ta[_AREA], tb[_AREA]
    index = nonzero_indices((area_a > 0) & (area_b > 0) & (intersection_bound(ta, tb) > 0))
    if index.numel() == 0:
        return iou
    if index.numel() < ta.shape[1]:
        ta, tb = ta.index_select(1, index), tb.index_select(1, index)
        area_a, area_b = area_a.index_select(0, index), area_b.index_select(0, index)
    inter = intersection_area(ta, tb)
    return iou.index_copy_(0, index, (inter / (area_a + area_b - inter)).clamp(0.0, 1.0))


@torch.no_grad()
def rotated_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Exact IoU of every pair of rotated boxes.

    Args:
        a: ``[N, 5]`` boxes ``[cx, cy, w, h, degrees clockwise]``.
        b: ``[M, 5]`` boxes, same convention.

    Returns:
        ``[N, M]`` IoU in ``[0, 1]``, in the promoted floating dtype of ``a`` and ``b``, without
        gradient (for matching, NMS and evaluation, not as a loss). Pairs whose bounding circles
        are apart are 0 without being computed. CPU tensors go through the numpy kernels (in
        float64), others through the torch kernels (in the promoted dtype).
    """
    _check_boxes("a", a)
    _check_boxes("b", b)
    a, b = _as_float(a, b)
    if a.device.type == "cpu" and b.device.type == "cpu":
        return _np_rotated_iou(a, b)
    return _torch_rotated_iou(a, b)


def _torch_rotated_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``rotated_iou``'s torch kernel (any device), for float ``[N, 5] x [M, 5]`` boxes."""
    n, m = a.shape[0], b.shape[0]
    out = a.new_zeros(n, m)
    if n == 0 or m == 0:
        return out
    ta, tb = box_table(a), box_table(b)
    rows_per_chunk = max(1, _DENSE_CHUNK // m)  # bounds the memory of the pre-filter's [n, m] test
    for start in range(0, n, rows_per_chunk):
        part = ta[:, start : start + rows_per_chunk]
        dx = part[_CX, :, None] - tb[_CX, None, :]
        dy = part[_CY, :, None] - tb[_CY, None, :]
        reach = part[_RADIUS, :, None] + tb[_RADIUS, None, :]
        near = (dx * dx + dy * dy <= reach * reach) & (part[_AREA, :, None] > 0) & (tb[_AREA, None, :] > 0)
        flat = nonzero_indices(near.view(-1))
        if flat.numel():
            iou = table_iou(part.index_select(1, flat // m), tb.index_select(1, flat % m))
            out.view(-1).index_copy_(0, flat + start * m, iou)
    return out


@torch.no_grad()
def rotated_iou_pairs(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Exact IoU of paired rotated boxes, element-wise.

    Args:
        a: ``[K, 5]`` boxes ``[cx, cy, w, h, degrees clockwise]``.
        b: ``[K, 5]`` boxes; ``a[k]`` is compared with ``b[k]``.

    Returns:
        ``[K]`` IoU in ``[0, 1]`` in the promoted floating dtype, without gradient (for matching
        and evaluation, not as a loss).
    """
    _check_boxes("a", a)
    _check_boxes("b", b)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"rotated_iou_pairs: a has {a.shape[0]} boxes but b has {b.shape[0]}")
    a, b = _as_float(a, b)
    if a.device.type == "cpu" and b.device.type == "cpu":
        iou = np_table_iou(np_box_table(_float64(a)), np_box_table(_float64(b)))
        return torch.from_numpy(iou).to(a.dtype)
    return table_iou(box_table(a), box_table(b))


def table_pairs(table: torch.Tensor, min_iou: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Index pairs ``i < j`` of boxes whose bounding circles meet (both of positive area).

    With ``min_iou > 0``, only pairs that might reach that IoU: the intersection lies in the lens of
    the two circles, which fits in a ``(r_a + r_b - d) x 2 min(r_a, r_b)`` rectangle, so
    ``IoU >= t`` needs ``d <= r_a + r_b - t (A_a + A_b) / (2 (1 + t) min(r_a, r_b))``.

    Uses a uniform grid with cells as wide as the largest bounding radius; each box tests only the
    boxes in the cells within its radius plus the largest radius: near-linear in N for scenes of
    similar-sized boxes.

    Args:
        table: ``[8, N]`` box table (``box_table``).
        min_iou: the IoU the pairs must be able to reach (0: any overlap).

    Returns:
        Two ``[P]`` long tensors ``i, j`` with ``i < j`` (in no particular order).
    """
    empty = torch.empty(0, dtype=torch.long, device=table.device)
    table = table.detach()
    alive = nonzero_indices(table[_AREA] > 0)
    if alive.numel() < 2:
        return empty, empty
    live = table.index_select(1, alive)
    cx, cy, radius, area = live[_CX], live[_CY], live[_RADIUS], live[_AREA]
    shrink = max(min_iou, 0.0) / (2 * (1 + max(min_iou, 0.0)))
    cell = float(radius.max())  # a partner is at most r + r_max away: 2 cells at most
    # (A_a + A_b) / min(r_a, r_b) >= A_a / r_a, so no partner of a is farther than this:
    reach = radius + cell - shrink * area / radius
    x0, y0 = float(cx.min()), float(cy.min())
    gx = torch.floor((cx - x0) / cell).long()
    gy = torch.floor((cy - y0) / cell).long()
    rows = int(gy.max()) + 5  # spare rows above and below keep neighbouring columns apart in the key
    key = gx * rows + gy + 2
    key_sorted, order = torch.sort(key)
    # Sorted by cell, each box searches the cells its reach touches in its own column (only after
    # itself in that order) and in the next two columns; earlier partners search for it instead.
    cx, cy, radius, area, alive, key, gx = (
        t.index_select(0, order) for t in (cx, cy, radius, area, alive, key, gx)
    )
    row_lo = torch.floor((cy - reach.index_select(0, order) - y0) / cell).long().clamp(min=-1)
    row_hi = torch.floor((cy + reach.index_select(0, order) - y0) / cell).long()
    col_hi = torch.floor((cx + reach.index_select(0, order) - x0) / cell).long()
    column = key - key % rows  # key of row -2 of the box's own column
    lo = torch.searchsorted(key_sorted, torch.cat([column + k * rows + row_lo + 2 for k in range(3)]))
    hi = torch.searchsorted(
        key_sorted, torch.cat([column + k * rows + row_hi + 2 for k in range(3)]), right=True
    )
    position = torch.arange(alive.numel(), device=table.device)
    lo[: position.numel()] = torch.maximum(lo[: position.numel()], position + 1)
    reached = torch.cat([col_hi >= gx + k for k in range(3)])
    hi = torch.where(reached, hi, lo)
    counts = (hi - lo).clamp(min=0)
    total = int(counts.sum())
    if total == 0:
        return empty, empty
    first = _repeat(position.repeat(3), counts)
    second = _repeat(lo - (counts.cumsum(0) - counts), counts) + torch.arange(total, device=table.device)
    columns = torch.stack([cx, cy, radius, area])
    own = _repeat(columns.repeat(1, 3).view(-1), counts.repeat(4)).view(4, -1)  # [4, total]
    other = columns.index_select(1, second)
    dx, dy, reach = own[0] - other[0], own[1] - other[1], own[2] + other[2]
    if shrink > 0:
        reach = (reach - shrink * (own[3] + other[3]) / torch.minimum(own[2], other[2])).clamp(min=0)
    near = nonzero_indices(dx * dx + dy * dy <= reach * reach)
    i = alive.index_select(0, first.index_select(0, near))
    j = alive.index_select(0, second.index_select(0, near))
    return torch.minimum(i, j), torch.maximum(i, j)


def candidate_pairs(boxes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Index pairs ``i < j`` of ``[N, 5]`` boxes that may overlap (bounding circles meet, both of
    positive area): two ``[P]`` long tensors, in no particular order (see ``table_pairs``)."""
    _check_boxes("boxes", boxes)
    if not boxes.dtype.is_floating_point:
        boxes = boxes.to(torch.get_default_dtype())
    return table_pairs(box_table(boxes))


# ---------------------------------------------------------------------------------------------
# numpy float64 kernels, used for CPU tensors (numpy's per-call overhead is a fraction of torch's,
# which dominates at the sizes NMS and evaluation see). Same box tables, as ``[8, N]`` float64
# arrays; ``tests/models/test_rotated_iou.py`` checks that they agree with the torch kernels.
# ---------------------------------------------------------------------------------------------

Array = np.ndarray

_DENSE_PAIRS = 1 << 15
"""``np_near_pairs`` tests every pair outright when there are at most this many."""

_CELL = 0.5
"""``np_near_pairs``' grid cells are this fraction of the largest reach (measured best)."""


def np_box_table(boxes: Array) -> Array:
    """``box_table`` for a ``[N, 5]`` array -> ``[8, N]`` float64 (same rows)."""
    boxes = np.asarray(boxes, dtype=np.float64)
    cx, cy, w, h, angle = boxes.T
    rad = np.deg2rad(angle)
    area = w.clip(0, None) * h.clip(0, None)
    return np.stack([cx, cy, 0.5 * w, 0.5 * h, np.cos(rad), np.sin(rad), area, 0.5 * np.hypot(w, h)])


def _np_relative(ta: Array, tb: Array) -> tuple[Array, Array, Array, Array]:
    """``_relative`` on numpy box tables: ``b``'s centre in ``a``'s frame and their relative turn."""
    dx, dy = tb[_CX] - ta[_CX], tb[_CY] - ta[_CY]
    cos_a, sin_a, cos_b, sin_b = ta[_COS], ta[_SIN], tb[_COS], tb[_SIN]
    return (
        dx * cos_a + dy * sin_a,
        dy * cos_a - dx * sin_a,
        cos_b * cos_a + sin_b * sin_a,
        sin_b * cos_a - cos_b * sin_a,
    )


def np_intersection_area(ta: Array, tb: Array) -> Array:
    """Exact intersection area of paired boxes from numpy box tables ``[8, K] x2 -> [K]`` (float64).

    In ``a``'s frame ``a`` is ``R = [-p, p] x [-q, q]`` and ``b`` a turned rectangle ``Q``. With
    ``G(X)`` the area of ``Q`` within ``x <= X, |y| <= q``, the answer is ``G(p) - G(-p)``, and by
    Green's theorem ``G(X)`` is the integral of ``(x - X) dy`` along the parts of ``Q``'s four edges
    inside that region: the region's own boundary adds nothing (``x = X`` there, or ``dy = 0``).
    Each edge part is an interval of the edge's parameter (a Liang-Barsky clip), so everything is
    fixed-size arithmetic. An edge on (or near) the region's boundary contributes nothing (or
    almost nothing) whether it is counted or not, so coincident and touching sides are exact.
    """
    ux, uy, cos, sin = _np_relative(ta, tb)
    hw, hh = tb[_HW], tb[_HH]
    a1, a2, b1, b2 = hw * cos, hw * sin, hh * sin, hh * cos
    u1, u2, v1, v2 = a1 + b1, a1 - b1, a2 + b2, a2 - b2
    # Q's corners (-w,-h), (w,-h), (w,h), (-w,h) turned and shifted; edge k runs from corner k.
    px = np.concatenate([ux - u2, ux + u1, ux + u2, ux - u1])  # [4K]
    py = np.concatenate([uy - v1, uy + v2, uy + v1, uy - v2])
    dx = np.concatenate([2 * a1, -2 * b1, -2 * a1, 2 * b1])
    dy = np.concatenate([2 * a2, 2 * b2, -2 * a2, -2 * b2])
    p = np.concatenate([ta[_HW]] * 4)
    q = np.concatenate([ta[_HH]] * 4)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # |y| <= q: t between the two crossings (for dy == 0 the edge adds nothing anyway).
        low, high = (-q - py) / dy, (q - py) / dy
        y_in = np.fmin(low, high).clip(0, 1)
        y_out = np.fmax(low, high).clip(0, 1)
        # x <= X for X = p and X = -p, stacked: [8K]. Dividing by a signed zero gives the
        # infinity on the right side (the sign bit, not dx < 0, says which end is cut).
        dx2 = np.concatenate([dx, dx])
        gap = np.concatenate([p, -p]) - np.concatenate([px, px])  # X - x(0)
        t = (gap / dx2).clip(0, 1)
    backward = np.signbit(dx2).astype(np.float64)  # 1 where x decreases along the edge
    t0 = np.fmax(np.fmin(t, backward), np.concatenate([y_in, y_in]))  # nan (edge on x = X) -> any
    t1 = np.fmin(np.fmax(t, backward), np.concatenate([y_out, y_out]))
    length = (t1 - t0).clip(0, 1)
    t0 += t1
    t0 *= 0.5 * dx2
    t0 -= gap
    t0 *= length
    t0 *= np.concatenate([dy, dy])  # integral of (x - X) dy over the edge part
    k = ta.shape[1]
    per_edge = t0[: 4 * k] - t0[4 * k :]
    area = per_edge.reshape(4, k).sum(0)
    return area.clip(0, None)


def _np_overlap_1d(u: Array, e: Array, h: Array) -> Array:
    return np.minimum(h + e - np.abs(u), 2 * np.minimum(h, e)).clip(0, None)


def np_intersection_bound(ta: Array, tb: Array) -> Array:
    """``intersection_bound`` on numpy box tables ``[8, K] x2 -> [K]``."""
    ux, uy, cos, sin = _np_relative(ta, tb)
    return _np_upper(ta, tb, ux, uy, np.abs(cos), np.abs(sin))


def _np_upper(ta: Array, tb: Array, ux: Array, uy: Array, cos: Array, sin: Array) -> Array:
    return np.minimum(*_containments(ta, tb, ux, uy, cos, sin, _np_overlap_1d))


def np_intersection_bounds(ta: Array, tb: Array) -> tuple[Array, Array]:
    """Upper and lower bounds of the intersection area of paired boxes, ``[8, K] x2 -> 2 x [K]``.

    The upper bound is ``intersection_bound``'s. The lower bound is the overlap of ``a`` with an
    upright (in ``a``'s frame) rectangle inside ``b``: the one about ``b``'s centre whose corners lie
    on ``b``'s sides, with half sides ``(p |c| - q |s|, q |c| - p |s|) / (c^2 - s^2)`` for ``b``'s half
    sides ``p, q`` and relative turn ``c, s`` (none, so 0, once the turn nears 45 degrees). It is
    tight for nearly aligned boxes, as the candidates of one person are.
    """
    ux, uy, cos, sin = _np_relative(ta, tb)
    cos, sin = np.abs(cos), np.abs(sin)
    upper = _np_upper(ta, tb, ux, uy, cos, sin)
    hwa, hha, hwb, hhb = ta[_HW], ta[_HH], tb[_HW], tb[_HH]
    det = cos * cos - sin * sin
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        half_w = ((hwb * cos - hhb * sin) / det).clip(0, None)
        half_h = ((hhb * cos - hwb * sin) / det).clip(0, None)
    half_w[det <= 0] = 0.0
    inner = _np_overlap_1d(ux, half_w, hwa) * _np_overlap_1d(uy, half_h, hha)
    return upper, inner


def np_table_iou(ta: Array, tb: Array) -> Array:
    """``table_iou`` on numpy box tables ``[8, K] x2 -> [K]`` float64 in ``[0, 1]``."""
    iou = np.zeros(ta.shape[1])
    area_a, area_b = ta[_AREA], tb[_AREA]
    index = np.flatnonzero((area_a > 0) & (area_b > 0) & (np_intersection_bound(ta, tb) > 0))
    if index.size == 0:
        return iou
    if index.size < ta.shape[1]:
        ta, tb, area_a, area_b = (
            np.take(ta, index, axis=1),
            np.take(tb, index, axis=1),
            area_a[index],
            area_b[index],
        )
    inter = np_intersection_area(ta, tb)
    iou[index] = (inter / (area_a + area_b - inter)).clip(0, 1)
    return iou


def np_near_pairs(
    table: Array, queries: Array, data: Array, min_iou: float = 0.0, after: bool = False
) -> tuple[Array, Array]:
    """Pairs ``(q, d)`` of box indices (into ``table``'s columns) that may reach ``min_iou``.

    ``q`` is from ``queries`` and ``d`` from ``data`` (give boxes of positive area only); with
    ``after``, only ``d > q``. With ``min_iou = 0`` these are the pairs whose bounding circles meet.
    Otherwise the lens bound of ``table_pairs`` applies, loosened to a sum of per-box reaches: as
    ``(A_a + A_b) / min(r_a, r_b) >= A_a / r_a + A_b / r_b``, no pair with centres farther apart
    than ``rho_a + rho_b``, ``rho = r - s A / r``, ``s = t / (2 (1 + t))``, can reach IoU ``t``.

    A uniform grid covers the queries; each data box is entered in every cell its reach (plus the
    largest query reach) touches, and each query takes the entries of its own cell: near-linear
    work for scenes of similar-sized boxes.

    Returns:
        Two ``[P]`` int64 arrays ``q, d``, in no particular order.
    """
    empty = np.empty(0, dtype=np.int64)
    if queries.size == 0 or data.size == 0:
        return empty, empty
    shrink = max(min_iou, 0.0) / (2 * (1 + max(min_iou, 0.0)))
    radius = table[_RADIUS]
    rho = radius - (shrink * table[_AREA] / radius) if shrink > 0 else radius
    qx, qy, qrho = table[_CX, queries], table[_CY, queries], rho[queries]
    dx, dy, drho = table[_CX, data], table[_CY, data], rho[data]
    if queries.size * data.size <= _DENSE_PAIRS:  # few boxes: testing every pair is cheaper
        gap_x, gap_y = qx[:, None] - dx, qy[:, None] - dy
        limit = qrho[:, None] + drho
        close = gap_x * gap_x + gap_y * gap_y <= limit * limit
        if after:
            close &= queries[:, None] < data
        which, slot = np.nonzero(close)
        return queries[which], data[slot]
    reach = drho + float(qrho.max())
    x0, y0 = float(qx.min()), float(qy.min())
    width, height = float(qx.max()) - x0, float(qy.max()) - y0
    # Cells of half the largest reach, but never more cells than a few per box.
    cell = max(_CELL * float(reach.max()), math.sqrt(width * height / (4 * (queries.size + data.size))), 1e-9)
    cols, rows = int(width / cell) + 1, int(height / cell) + 1
    col_lo = np.floor((dx - reach - x0) / cell).clip(0, cols - 1).astype(np.int64)
    col_hi = np.floor((dx + reach - x0) / cell).clip(0, cols - 1).astype(np.int64)
    row_lo = np.floor((dy - reach - y0) / cell).clip(0, rows - 1).astype(np.int64)
    row_hi = np.floor((dy + reach - y0) / cell).clip(0, rows - 1).astype(np.int64)
    span_c, span_r = int((col_hi - col_lo).max()) + 1, int((row_hi - row_lo).max()) + 1
    col = col_lo + np.arange(span_c)[:, None, None]  # [span_c, 1, D]
    row = row_lo + np.arange(span_r)[:, None]  # [span_r, D]
    entered = np.flatnonzero(((col <= col_hi) & (row <= row_hi)).ravel())
    cell_of = (col * rows + row).ravel()[entered]
    owner = entered % data.size
    # A stable sort of 16-bit keys is a radix sort: far faster than sorting int64.
    by_cell = np.argsort(cell_of.astype(np.uint16) if cols * rows <= 1 << 16 else cell_of, kind="stable")
    owner = owner[by_cell]
    first_entry = np.zeros(cols * rows + 1, dtype=np.int64)
    np.cumsum(np.bincount(cell_of, minlength=cols * rows), out=first_entry[1:])
    query_cell = (((qx - x0) / cell).astype(np.int64) * rows + ((qy - y0) / cell).astype(np.int64)).clip(
        0, cols * rows - 1
    )
    lo = first_entry[query_cell]
    counts = first_entry[query_cell + 1] - lo
    total = int(counts.sum())
    if total == 0:
        return empty, empty
    slot = owner[np.arange(total) + np.repeat(lo - (np.cumsum(counts) - counts), counts)]
    which = np.repeat(np.arange(queries.size), counts)
    q, d = queries[which], data[slot]
    if after:
        later = np.flatnonzero(d > q)
        which, slot, q, d = which[later], slot[later], q[later], d[later]
    gap_x, gap_y = qx[which] - dx[slot], qy[which] - dy[slot]
    limit = qrho[which] + drho[slot]
    keep = np.flatnonzero(gap_x * gap_x + gap_y * gap_y <= limit * limit)
    return q[keep], d[keep]


_NUMPY_DTYPES = (torch.float32, torch.float64)
"""Dtypes whose torch tensors numpy can write in place."""


def _float64(boxes: torch.Tensor) -> Array:
    return boxes.detach().to(torch.float64).numpy()


def _np_rotated_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``rotated_iou``'s numpy kernel, for float CPU ``[N, 5] x [M, 5]`` boxes."""
    n, m = a.shape[0], b.shape[0]
    out = torch.zeros(n, m, dtype=a.dtype)
    if n and m:
        values = out.numpy() if a.dtype in _NUMPY_DTYPES else np.zeros((n, m))
        table = np.concatenate([np_box_table(_float64(a)), np_box_table(_float64(b))], axis=1)
        alive = np.flatnonzero(table[_AREA] > 0)
        rows, columns = alive[alive < n], alive[alive >= n]
        step = max(1, _DENSE_CHUNK // max(columns.size, 1))  # bounds the pairs in memory at once
        for start in range(0, rows.size, step):
            i, j = np_near_pairs(table, rows[start : start + step], columns)
            if i.size:
                values[i, j - n] = np_table_iou(np.take(table, i, axis=1), np.take(table, j, axis=1))
        if a.dtype not in _NUMPY_DTYPES:
            out.copy_(torch.from_numpy(values))
    return out
