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
shared with ``models.onms``: a box table holds what the pair computations need per box, computed
once per box rather than once per pair.
"""

from __future__ import annotations

import numpy as np
import torch

from models.boxes import BOX_DIM

_MAX_VERTICES = 8
"""The intersection of two convex quadrilaterals has at most 8 vertices."""

_DENSE_CHUNK = 1 << 22
"""At most this many pairs go through ``rotated_iou``'s pre-filter at once."""

# Rows of a box table.
_CX, _CY, _HW, _HH, _COS, _SIN, _AREA, _RADIUS = range(8)


def _nonzero(mask: torch.Tensor) -> torch.Tensor:
    """Indices of the true entries of a 1-D bool tensor -> ``[P]`` long (numpy's is far faster on CPU)."""
    if mask.device.type == "cpu":
        return torch.from_numpy(np.flatnonzero(mask.numpy()))
    return mask.nonzero().squeeze(1)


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
    cos, sin = cos.abs(), sin.abs()
    hwa, hha, hwb, hhb = ta[_HW], ta[_HH], tb[_HW], tb[_HH]
    in_a = _overlap_1d(ux, hwb * cos + hhb * sin, hwa) * _overlap_1d(uy, hwb * sin + hhb * cos, hha)
    # a's centre in b's frame (the relative turn's |cos|, |sin| are the same both ways).
    dx, dy = ta[_CX] - tb[_CX], ta[_CY] - tb[_CY]
    vx = dx * tb[_COS] + dy * tb[_SIN]
    vy = dy * tb[_COS] - dx * tb[_SIN]
    in_b = _overlap_1d(vx, hwa * cos + hha * sin, hwb) * _overlap_1d(vy, hwa * sin + hha * cos, hhb)
    return torch.minimum(in_a, in_b)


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
    index = _nonzero((area_a > 0) & (area_b > 0) & (intersection_bound(ta, tb) > 0))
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
        ``[N, M]`` IoU in ``[0, 1]``, in the promoted floating dtype of ``a`` and ``b`` (computed in
        it), without gradient (for matching, NMS and evaluation, not as a loss). Pairs whose
        bounding circles are apart are 0 without being computed.
    """
    _check_boxes("a", a)
    _check_boxes("b", b)
    a, b = _as_float(a, b)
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
        flat = _nonzero(near.view(-1))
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
    alive = _nonzero(table[_AREA] > 0)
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
    near = _nonzero(dx * dx + dy * dy <= reach * reach)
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
