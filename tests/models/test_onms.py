"""ONMS (models.nms) against a slow pure-Python reference of the thesis's Algorithm 1."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from models.boxes import box_corners
from models.nms import onms

F64 = torch.float64


def reference_onms(boxes: torch.Tensor, scores: torch.Tensor, threshold: float) -> list[int]:
    """Algorithm 1 as written: by score (ties: lower index first), keep a box unless its IoU with an
    already kept box is at or over the threshold. Shapely polygons, one pair at a time."""
    polygons = [Polygon(c) for c in box_corners(boxes.to(F64)).tolist()]
    order = sorted(range(len(polygons)), key=lambda i: (-float(scores[i]), i))
    kept: list[int] = []
    for i in order:
        p = polygons[i]
        suppressed = False
        for k in kept:
            q = polygons[k]
            inter = p.intersection(q).area
            union = p.area + q.area - inter
            if union > 0 and inter / union >= threshold:
                suppressed = True
                break
        if not suppressed:
            kept.append(i)
    return kept


@st.composite
def crowds(draw: st.DrawFn) -> tuple[torch.Tensor, torch.Tensor]:
    """A few people, each with several jittered candidate boxes; scores with ties."""
    seed = draw(st.integers(0, 2**31 - 1))
    people = draw(st.integers(1, 8))
    copies = draw(st.integers(1, 8))
    g = torch.Generator().manual_seed(seed)
    centre = torch.rand(people, 2, generator=g, dtype=F64) * draw(st.sampled_from([50.0, 300.0, 1000.0]))
    size = 20 + torch.rand(people, 2, generator=g, dtype=F64) * 100
    angle = torch.rand(people, 1, generator=g, dtype=F64) * 360 - 180
    base = torch.cat([centre, size, angle], dim=1).repeat_interleave(copies, dim=0)
    noise = torch.randn(base.shape, generator=g, dtype=F64)
    boxes = base.clone()
    boxes[:, :2] += noise[:, :2] * 0.15 * base[:, 2:3]
    boxes[:, 2:4] *= 1 + 0.15 * noise[:, 2:4].clamp(-3, 3)
    boxes[:, 4] += 15 * noise[:, 4]
    levels = draw(st.sampled_from([3, 1000]))  # few levels: many ties
    scores = torch.randint(0, levels, (boxes.shape[0],), generator=g).to(F64) / levels
    return boxes, scores


@settings(max_examples=80, deadline=None)
@given(crowds(), st.floats(0.05, 0.95))
def test_matches_the_reference(crowd: tuple[torch.Tensor, torch.Tensor], threshold: float) -> None:
    boxes, scores = crowd
    kept = onms(boxes, scores, threshold)
    assert kept.dtype == torch.long
    assert kept.tolist() == reference_onms(boxes, scores, threshold)


@settings(max_examples=20, deadline=None)
@given(crowds(), st.floats(0.2, 0.8))
def test_float32_matches_the_reference(crowd: tuple[torch.Tensor, torch.Tensor], threshold: float) -> None:
    boxes, scores = crowd
    boxes, scores = boxes.float(), scores.float()
    # Shapely works on the same (float32-rounded) boxes; decisions within rounding of the threshold
    # may differ, so compare only away from it.
    kept = onms(boxes, scores, threshold).tolist()
    reference = reference_onms(boxes, scores, threshold)
    if kept != reference:
        from models.iou import rotated_iou

        iou = rotated_iou(boxes.double(), boxes.double())
        assert ((iou - threshold).abs() < 1e-4).any()


def crowd(
    *, seed: int, people: int, extent: float, repeat: int, jitter: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """``people`` random people in ``extent`` px, each detected ``repeat`` times with centres and
    angles jittered by ``jitter`` (px, degrees); random scores. float64."""
    g = torch.Generator().manual_seed(seed)
    persons = torch.cat(
        [
            torch.rand(people, 2, generator=g) * extent,
            40 + torch.rand(people, 1, generator=g) * 30,
            90 + torch.rand(people, 1, generator=g) * 60,
            torch.rand(people, 1, generator=g) * 180,
        ],
        dim=1,
    ).double()
    boxes = persons.repeat_interleave(repeat, dim=0)
    boxes[:, :2] += torch.randn(boxes.shape[0], 2, generator=g, dtype=F64) * jitter
    boxes[:, 4] += torch.randn(boxes.shape[0], generator=g, dtype=F64) * jitter
    return boxes, torch.rand(boxes.shape[0], generator=g, dtype=F64)


def test_a_crowded_frame_matches_the_reference() -> None:
    boxes, scores = crowd(seed=7, people=25, extent=800, repeat=12, jitter=8)
    for threshold in (0.3, 0.45, 0.7):
        assert onms(boxes, scores, threshold).tolist() == reference_onms(boxes, scores, threshold)


def test_ties_keep_the_lower_index_first() -> None:
    box = [0.0, 0.0, 10.0, 20.0, 30.0]
    far = [500.0, 0.0, 10.0, 20.0, 30.0]
    boxes = torch.tensor([far, box, box, far])
    scores = torch.tensor([0.5, 0.9, 0.9, 0.5])
    assert onms(boxes, scores, 0.5).tolist() == [1, 0]


def test_kept_indices_come_in_score_order() -> None:
    boxes = torch.tensor([[100.0 * k, 0.0, 10.0, 20.0, 0.0] for k in range(6)])
    scores = torch.tensor([0.1, 0.6, 0.3, 0.9, 0.2, 0.5])
    assert onms(boxes, scores, 0.5).tolist() == [3, 1, 5, 2, 4, 0]


def test_iou_at_the_threshold_suppresses() -> None:
    # Intersection 2, union 4: IoU exactly 0.5.
    boxes = torch.tensor([[0.0, 0.0, 3.0, 1.0, 0.0], [1.0, 0.0, 3.0, 1.0, 0.0]], dtype=F64)
    scores = torch.tensor([0.9, 0.8], dtype=F64)
    assert onms(boxes, scores, 0.5).tolist() == [0]
    assert onms(boxes, scores, math.nextafter(0.5, 1.0)).tolist() == [0, 1]


def test_thresholds_at_the_extremes() -> None:
    boxes = torch.tensor(
        [[0.0, 0.0, 10.0, 10.0, 0.0], [1000.0, 0.0, 10.0, 10.0, 0.0], [0.0, 0.0, 10.0, 10.0, 0.0]]
    )
    scores = torch.tensor([0.2, 0.9, 0.5])
    # At or below 0 every IoU (even 0, far apart) reaches the threshold: only the best is kept.
    assert onms(boxes, scores, 0.0).tolist() == [1]
    # Over 1 nothing reaches it.
    assert onms(boxes, scores, 1.01).tolist() == [1, 2, 0]


def test_zero_area_boxes_are_kept_and_never_suppress() -> None:
    boxes = torch.tensor(
        [[0.0, 0.0, 0.0, 10.0, 0.0], [0.0, 0.0, 10.0, 10.0, 0.0], [0.0, 0.0, 0.0, 10.0, 0.0]]
    )
    scores = torch.tensor([0.9, 0.5, 0.1])
    assert onms(boxes, scores, 0.3).tolist() == [0, 1, 2]


def test_empty_and_single_inputs() -> None:
    kept = onms(torch.zeros(0, 5), torch.zeros(0), 0.5)
    assert kept.dtype == torch.long and kept.numel() == 0
    assert onms(torch.tensor([[0.0, 0.0, 1.0, 1.0, 0.0]]), torch.tensor([0.3]), 0.5).tolist() == [0]


def test_non_finite_inputs_are_refused() -> None:
    boxes = torch.tensor([[0.0, 0.0, 10.0, 10.0, 0.0]] * 4)
    scores = torch.tensor([0.1, 0.2, 0.3, 0.4])
    bad = boxes.clone()
    bad[1, 2] = float("nan")
    bad[3, 4] = float("inf")
    with pytest.raises(
        ValueError, match=r"boxes has 2 row\(s\) with NaN or infinite values \(first at index 1\)"
    ):
        onms(bad, scores, 0.5)
    bad_scores = scores.clone()
    bad_scores[2] = float("-inf")
    with pytest.raises(ValueError, match=r"scores has 1 row\(s\)"):
        onms(boxes, bad_scores, 0.5)
    with pytest.raises(ValueError, match="iou_threshold must be finite"):
        onms(boxes, scores, float("nan"))


def test_mismatched_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match=r"boxes must have shape \[N, 5\]"):
        onms(torch.zeros(3, 4), torch.zeros(3), 0.5)
    with pytest.raises(ValueError, match=r"scores must have shape \[3\]"):
        onms(torch.zeros(3, 5), torch.zeros(4), 0.5)
    with pytest.raises(ValueError, match=r"scores must have shape \[3\]"):
        onms(torch.zeros(3, 5), torch.zeros(3, 1), 0.5)


@settings(max_examples=40, deadline=None)
@given(crowds(), st.floats(0.05, 0.95))
def test_numpy_and_torch_kernels_agree(crowd: tuple[torch.Tensor, torch.Tensor], threshold: float) -> None:
    import models.nms as onms_module

    boxes, scores = crowd
    order = torch.sort(scores, descending=True, stable=True).indices
    expected = onms_module._torch_onms(boxes, order, threshold).tolist()
    assert onms(boxes, scores, threshold).tolist() == expected
    first_block = onms_module._FIRST_BLOCK
    try:  # small rank blocks, so that the later blocks meet boxes kept in earlier ones
        onms_module._FIRST_BLOCK = 3
        assert onms(boxes, scores, threshold).tolist() == expected
    finally:
        onms_module._FIRST_BLOCK = first_block


def test_a_large_crowd_matches_the_torch_kernel() -> None:
    # Enough boxes for several rank blocks (the numpy kernel's first block is N / 5).
    import models.nms as onms_module

    boxes, scores = crowd(seed=3, people=60, extent=1500, repeat=20, jitter=10)
    order = torch.sort(scores, descending=True, stable=True).indices
    for threshold in (0.3, 0.45, 0.7):
        kept = onms(boxes, scores, threshold).tolist()
        assert kept == onms_module._torch_onms(boxes, order, threshold).tolist()
        assert 50 <= len(kept) < boxes.shape[0] // 2
