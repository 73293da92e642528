"""Exact rotated IoU (models.iou) against shapely, its invariances and edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

import models.iou as rotated
from models.boxes import bounding_radius, box_corners
from models.iou import candidate_pairs, rotated_iou, rotated_iou_pairs

F64 = torch.float64


def shapely_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The slow reference: ``[N, 5] x [M, 5] -> [N, M]`` with shapely polygons, float64."""
    pa = [Polygon(c) for c in box_corners(a.to(F64)).tolist()]
    pb = [Polygon(c) for c in box_corners(b.to(F64)).tolist()]
    out = torch.zeros(len(pa), len(pb), dtype=F64)
    for i, p in enumerate(pa):
        for j, q in enumerate(pb):
            inter = p.intersection(q).area
            union = p.area + q.area - inter
            out[i, j] = inter / union if union > 0 else 0.0
    return out


@st.composite
def box_groups(draw: st.DrawFn, max_size: int = 6) -> torch.Tensor:
    """Boxes placed near a common centre, so that overlaps (and nesting) are common."""
    n = draw(st.integers(1, max_size))
    spread = draw(st.sampled_from([5.0, 40.0, 150.0]))
    rows = []
    for _ in range(n):
        rows.append(
            [
                draw(st.floats(-spread, spread)),
                draw(st.floats(-spread, spread)),
                draw(st.floats(1.0, 200.0)),
                draw(st.floats(1.0, 200.0)),
                draw(st.floats(-360.0, 360.0)),
            ]
        )
    return torch.tensor(rows, dtype=F64)


@settings(max_examples=150, deadline=None)
@given(box_groups(), box_groups())
def test_matches_shapely(a: torch.Tensor, b: torch.Tensor) -> None:
    iou = rotated_iou(a, b)
    assert iou.dtype == F64 and iou.shape == (a.shape[0], b.shape[0])
    assert torch.allclose(iou, shapely_iou(a, b), atol=1e-5, rtol=0)


@settings(max_examples=40, deadline=None)
@given(box_groups(), box_groups())
def test_symmetric(a: torch.Tensor, b: torch.Tensor) -> None:
    assert torch.allclose(rotated_iou(a, b), rotated_iou(b, a).T, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(box_groups(), box_groups(), st.floats(-3000, 3000), st.floats(-3000, 3000))
def test_invariant_under_common_translation(a: torch.Tensor, b: torch.Tensor, tx: float, ty: float) -> None:
    shift = torch.tensor([tx, ty, 0.0, 0.0, 0.0], dtype=F64)
    assert torch.allclose(rotated_iou(a + shift, b + shift), rotated_iou(a, b), atol=1e-9)


def _rotate_about(boxes: torch.Tensor, px: float, py: float, degrees: float) -> torch.Tensor:
    """The same boxes after a clockwise (on screen) turn of the whole scene about ``(px, py)``."""
    rad = math.radians(degrees)
    out = boxes.clone()
    dx, dy = boxes[:, 0] - px, boxes[:, 1] - py
    out[:, 0] = px + dx * math.cos(rad) - dy * math.sin(rad)
    out[:, 1] = py + dx * math.sin(rad) + dy * math.cos(rad)
    out[:, 4] += degrees
    return out


@settings(max_examples=40, deadline=None)
@given(box_groups(), box_groups(), st.floats(-200, 200), st.floats(-200, 200), st.floats(-360, 360))
def test_invariant_under_common_rotation(
    a: torch.Tensor, b: torch.Tensor, px: float, py: float, degrees: float
) -> None:
    turned = rotated_iou(_rotate_about(a, px, py, degrees), _rotate_about(b, px, py, degrees))
    assert torch.allclose(turned, rotated_iou(a, b), atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(box_groups(), box_groups(), st.integers(-3, 3))
def test_invariant_under_half_turns_of_a_box(a: torch.Tensor, b: torch.Tensor, k: int) -> None:
    turned = a.clone()
    turned[:, 4] += 180.0 * k
    assert torch.allclose(rotated_iou(turned, b), rotated_iou(a, b), atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(box_groups())
def test_identical_boxes_have_iou_one(a: torch.Tensor) -> None:
    assert torch.allclose(rotated_iou(a, a).diagonal(), torch.ones(a.shape[0], dtype=F64), atol=1e-9)
    assert torch.allclose(rotated_iou(a.float(), a.float()).diagonal(), torch.ones(a.shape[0]), atol=1e-5)


@settings(max_examples=40, deadline=None)
@given(
    box_groups(max_size=1), st.floats(0.05, 0.95), st.floats(-360, 360), st.floats(-1, 1), st.floats(-1, 1)
)
def test_nested_box_gives_the_area_ratio(
    outer: torch.Tensor, scale: float, turn: float, fx: float, fy: float
) -> None:
    cx, cy, w, h, _ = outer[0].tolist()
    # A box whose bounding circle fits inside the outer box's inscribed circle, anywhere in it.
    radius = scale * min(w, h) / 2
    room = min(w, h) / 2 - radius
    inner_w, inner_h = radius * 2 * math.cos(0.5), radius * 2 * math.sin(0.5)
    inner = torch.tensor([[cx + fx * room / 1.5, cy + fy * room / 1.5, inner_w, inner_h, turn]], dtype=F64)
    assert float(bounding_radius(inner)[0]) <= min(w, h) / 2 + 1e-9
    expected = inner_w * inner_h / (w * h)
    assert float(rotated_iou(outer, inner)[0, 0]) == pytest.approx(expected, rel=1e-9, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(box_groups(max_size=1), st.sampled_from([0, 1, 2, 3]), st.floats(0.0, 50.0))
def test_touching_and_disjoint_boxes_have_iou_zero(a: torch.Tensor, side: int, gap: float) -> None:
    cx, cy, w, h, angle = a[0].tolist()
    rad = math.radians(angle)
    # Step along the box's own axes (x: width, y: height) by the side length plus a gap.
    axis_x, axis_y = (math.cos(rad), math.sin(rad)), (-math.sin(rad), math.cos(rad))
    sign = 1 if side < 2 else -1
    step, axis = (w + gap, axis_x) if side % 2 == 0 else (h + gap, axis_y)
    b = torch.tensor([[cx + sign * step * axis[0], cy + sign * step * axis[1], w, h, angle]], dtype=F64)
    iou = float(rotated_iou(a, b)[0, 0])
    assert 0.0 <= iou < 1e-9
    assert float(rotated_iou(a.float(), b.float())[0, 0]) < 1e-5
    if gap > 1e-3:
        assert iou == 0.0


def test_zero_area_boxes_have_iou_zero_not_nan() -> None:
    boxes = torch.tensor(
        [[0, 0, 0, 10, 0], [0, 0, 10, 0, 30], [0, 0, 0, 0, 0], [0, 0, -5, 10, 0], [0, 0, 10, 10, 0]],
        dtype=F64,
    )
    for dtype in (torch.float32, F64):
        iou = rotated_iou(boxes.to(dtype), boxes.to(dtype))
        assert not torch.isnan(iou).any()
        assert iou[:4].abs().sum() == 0 and iou[:, :4].abs().sum() == 0
        assert iou[4, 4] == pytest.approx(1.0)
        assert rotated_iou_pairs(boxes.to(dtype), boxes.to(dtype))[:4].abs().sum() == 0


@settings(max_examples=40, deadline=None)
@given(box_groups(), box_groups(), st.floats(0, 2048), st.floats(0, 2048))
def test_float32_agrees_with_float64(a: torch.Tensor, b: torch.Tensor, tx: float, ty: float) -> None:
    # Far from the image origin too: each pair is computed in its first box's frame.
    shift = torch.tensor([tx, ty, 0.0, 0.0, 0.0], dtype=F64)
    single = rotated_iou((a + shift).float(), (b + shift).float())
    assert single.dtype == torch.float32
    assert torch.allclose(single.double(), rotated_iou(a, b), atol=1e-4)


def test_empty_inputs() -> None:
    some = torch.tensor([[0.0, 0.0, 10.0, 10.0, 0.0]])
    empty = torch.zeros(0, 5)
    assert rotated_iou(empty, some).shape == (0, 1)
    assert rotated_iou(some, empty).shape == (1, 0)
    assert rotated_iou(empty, empty.double()).dtype == F64
    assert rotated_iou_pairs(empty, empty).shape == (0,)
    i, j = candidate_pairs(empty)
    assert i.numel() == j.numel() == 0


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match=r"\[N, 5\]"):
        rotated_iou(torch.zeros(3, 4), torch.zeros(2, 5))
    with pytest.raises(ValueError, match="a has 3 boxes but b has 2"):
        rotated_iou_pairs(torch.zeros(3, 5), torch.zeros(2, 5))


def test_integer_boxes_give_float_iou() -> None:
    a = torch.tensor([[0, 0, 4, 2, 0]])
    b = torch.tensor([[1, 0, 4, 2, 0]])
    assert rotated_iou(a, b).dtype == torch.get_default_dtype()
    assert float(rotated_iou(a, b)[0, 0]) == pytest.approx(6 / 10)


@settings(max_examples=40, deadline=None)
@given(box_groups(), box_groups())
def test_pairs_match_the_matrix(a: torch.Tensor, b: torch.Tensor) -> None:
    k = min(a.shape[0], b.shape[0])
    assert torch.allclose(rotated_iou_pairs(a[:k], b[:k]), rotated_iou(a[:k], b[:k]).diagonal(), atol=1e-12)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 200), st.floats(20, 2000))
def test_candidate_pairs_are_exactly_the_meeting_circles(seed: int, n: int, spread: float) -> None:
    g = torch.Generator().manual_seed(seed)
    boxes = torch.cat(
        [
            torch.rand(n, 2, generator=g) * spread,
            torch.rand(n, 2, generator=g) * 80,
            torch.rand(n, 1, generator=g) * 180,
        ],
        dim=1,
    ).double()
    boxes[::5, 2:4] *= 4  # a few large boxes
    boxes[::11, 2] = 0  # and some without area
    i, j = candidate_pairs(boxes)
    assert bool((i < j).all())
    got = set(zip(i.tolist(), j.tolist(), strict=True))
    assert len(got) == i.numel()
    radius = bounding_radius(boxes)
    meet = torch.cdist(boxes[:, :2], boxes[:, :2]) <= radius[:, None] + radius[None, :]
    alive = boxes[:, 2] * boxes[:, 3] > 0
    expected = torch.triu(meet & alive[:, None] & alive[None, :], diagonal=1).nonzero().tolist()
    assert got == {(p, q) for p, q in expected}


@pytest.mark.parametrize(
    ("kernel", "clip"), [("numpy", "np_intersection_area"), ("torch", "intersection_area")]
)
def test_far_apart_pairs_are_never_clipped(monkeypatch: pytest.MonkeyPatch, kernel: str, clip: str) -> None:
    clipped: list[int] = []
    real = getattr(rotated, clip)

    def counting(ta: torch.Tensor, tb: torch.Tensor) -> torch.Tensor:
        clipped.append(ta.shape[1])
        return real(ta, tb)

    monkeypatch.setattr(rotated, clip, counting)
    # 50 boxes in a row 100 px apart, each overlapping only itself in the other set.
    a = torch.tensor([[100.0 * k, 0.0, 30.0, 60.0, 10.0 * k] for k in range(50)])
    b = a + torch.tensor([5.0, 0.0, 0.0, 0.0, 3.0])
    iou = rotated_iou(a, b) if kernel == "numpy" else rotated._torch_rotated_iou(a, b)
    assert clipped == [50]
    assert (iou.diagonal() > 0.5).all()
    assert (iou - torch.diag(iou.diagonal())).abs().sum() == 0


def _awkward_pairs(seed: int, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``[k, 5]`` pairs of boxes: random overlaps plus identical, aligned, touching, half-turned,
    nested and zero-area ones (the cases where clipping kernels go wrong)."""
    g = torch.Generator().manual_seed(seed)

    def random_boxes() -> torch.Tensor:
        return torch.cat(
            [
                torch.rand(k, 2, generator=g, dtype=F64) * 60,
                5 + torch.rand(k, 2, generator=g, dtype=F64) * 80,
                torch.rand(k, 1, generator=g, dtype=F64) * 720 - 360,
            ],
            dim=1,
        )

    a, b = random_boxes(), random_boxes()
    part = k // 8
    b[:part] = a[:part]  # identical
    sl = slice(part, 2 * part)  # same angle, sharing a side line, shifted along it
    b[sl] = a[sl]
    b[sl, 3] = a[sl, 3] * 0.5
    rad = torch.deg2rad(a[sl, 4])
    b[sl, 0] = a[sl, 0] - torch.sin(rad) * a[sl, 3] * 0.25
    b[sl, 1] = a[sl, 1] + torch.cos(rad) * a[sl, 3] * 0.25
    sl = slice(2 * part, 3 * part)  # touching side by side
    b[sl] = a[sl]
    rad = torch.deg2rad(a[sl, 4])
    b[sl, 0] = a[sl, 0] + torch.cos(rad) * a[sl, 2]
    b[sl, 1] = a[sl, 1] + torch.sin(rad) * a[sl, 2]
    sl = slice(3 * part, 4 * part)  # upright and quarter or half turns
    a[sl, 4] = 0.0
    b[sl, 4] = 90.0 * torch.randint(-2, 3, (part,), generator=g).to(F64)
    sl = slice(4 * part, 5 * part)  # nested, same centre
    b[sl] = a[sl]
    b[sl, 2:4] = a[sl, 2:4] * 0.3
    a[5 * part : 5 * part + 3, 2] = 0.0  # zero area
    return a, b


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_numpy_and_torch_kernels_agree(seed: int) -> None:
    a, b = _awkward_pairs(seed, 400)
    ta, tb = rotated.box_table(a), rotated.box_table(b)
    na, nb = rotated.np_box_table(a.numpy()), rotated.np_box_table(b.numpy())
    assert np.allclose(na, ta.numpy(), rtol=0, atol=1e-12)
    live = (ta[rotated._AREA] > 0) & (tb[rotated._AREA] > 0)
    expected = rotated.intersection_area(ta, tb).numpy()[live.numpy()]
    got = rotated.np_intersection_area(na, nb)[live.numpy()]
    assert np.isfinite(got).all()
    assert np.allclose(got, expected, rtol=1e-9, atol=1e-9)
    bound = rotated.intersection_bound(ta, tb).numpy()
    upper, lower = rotated.np_intersection_bounds(na, nb)
    assert np.allclose(upper, bound, rtol=1e-12, atol=1e-9)
    exact = rotated.np_intersection_area(na, nb)
    assert (lower <= exact + 1e-9).all() and (exact <= upper + 1e-9).all()
    assert torch.allclose(rotated_iou_pairs(a, b), rotated.table_iou(ta, tb), rtol=0, atol=1e-9)
    # The whole matrix too, in both dtypes (the numpy kernel computes in float64).
    assert torch.allclose(rotated_iou(a, b), rotated._torch_rotated_iou(a, b), rtol=0, atol=1e-9)
    single = rotated_iou(a.float(), b.float())
    assert single.dtype == torch.float32
    assert torch.allclose(single, rotated._torch_rotated_iou(a.float(), b.float()), rtol=0, atol=1e-4)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 300), st.integers(1, 300), st.floats(20, 3000))
def test_near_pairs_are_exactly_the_meeting_circles(seed: int, n: int, m: int, spread: float) -> None:
    g = torch.Generator().manual_seed(seed)
    boxes = torch.cat(
        [torch.rand(n + m, 2, generator=g) * spread, 1 + torch.rand(n + m, 2, generator=g) * 120],
        dim=1,
    ).double()
    boxes = torch.cat([boxes, torch.zeros(n + m, 1, dtype=F64)], dim=1)
    table = rotated.np_box_table(boxes.numpy())
    rows, columns = np.arange(n), np.arange(n, n + m)
    got = set(zip(*(x.tolist() for x in rotated.np_near_pairs(table, rows, columns)), strict=True))
    radius = bounding_radius(boxes)
    meet = torch.cdist(boxes[:n, :2], boxes[n:, :2]) <= radius[:n, None] + radius[None, n:]
    assert got == {(p, q + n) for p, q in meet.nonzero().tolist()}


def test_results_carry_no_gradient() -> None:
    a = torch.tensor([[0.0, 0.0, 10.0, 20.0, 30.0]], requires_grad=True)
    b = torch.tensor([[3.0, 1.0, 10.0, 20.0, 20.0]])
    assert not rotated_iou(a, b).requires_grad
    assert not rotated_iou_pairs(a, b).requires_grad
    assert candidate_pairs(torch.cat([a, b]))[0].tolist() == [0]


@settings(max_examples=40, deadline=None)
@given(box_groups(max_size=12), st.floats(0.05, 0.95))
def test_pairs_that_may_reach_an_iou_include_all_that_do(boxes: torch.Tensor, min_iou: float) -> None:
    i, j = rotated.table_pairs(rotated.box_table(boxes), min_iou=min_iou)
    found = set(zip(i.tolist(), j.tolist(), strict=True))
    iou = rotated_iou(boxes, boxes)
    needed = {(p, q) for p, q in torch.triu(iou >= min_iou, diagonal=1).nonzero().tolist()}
    assert needed <= found
