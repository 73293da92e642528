"""The box convention: corners, area, angle periodicity (models.boxes)."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from models.boxes import (
    angle_difference,
    bounding_radius,
    box_area,
    box_corners,
    canonical_boxes,
    normalize_angle,
    radial_angle,
    snap_to_radial,
)

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
side = st.floats(0.5, 300.0)
angle = st.floats(-720.0, 720.0)


def _corner_set(corners: torch.Tensor) -> list[tuple[float, float]]:
    return sorted((round(float(x), 6), round(float(y), 6)) for x, y in corners)


def test_upright_box_corners_in_order() -> None:
    corners = box_corners(torch.tensor([10.0, 20.0, 4.0, 6.0, 0.0], dtype=torch.float64))
    expected = torch.tensor([[8.0, 17.0], [12.0, 17.0], [12.0, 23.0], [8.0, 23.0]], dtype=torch.float64)
    assert torch.allclose(corners, expected)


def test_angle_turns_clockwise_on_screen() -> None:
    # The body axis (+y, down on screen) turned 90 degrees clockwise points left (-x).
    corners = box_corners(torch.tensor([0.0, 0.0, 2.0, 10.0, 90.0], dtype=torch.float64))
    bottom_middle = 0.5 * (corners[2] + corners[3])
    assert torch.allclose(bottom_middle, torch.tensor([-5.0, 0.0], dtype=torch.float64), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(finite, finite, side, side, angle)
def test_corners_form_the_rectangle(cx: float, cy: float, w: float, h: float, a: float) -> None:
    box = torch.tensor([cx, cy, w, h, a], dtype=torch.float64)
    corners = box_corners(box)
    edges = corners.roll(-1, 0) - corners
    lengths = edges.norm(dim=1)
    assert torch.allclose(lengths, torch.tensor([w, h, w, h], dtype=torch.float64), rtol=1e-9, atol=1e-9)
    # Consistent winding: the shoelace area (screen coordinates) is +w*h.
    x, y = corners[:, 0], corners[:, 1]
    shoelace = 0.5 * float((x * y.roll(-1) - x.roll(-1) * y).sum())
    assert shoelace == pytest.approx(w * h, rel=1e-9, abs=1e-6)
    assert torch.allclose(corners.mean(0), box[:2], atol=1e-9)
    assert float((corners - box[:2]).norm(dim=1).max()) <= float(bounding_radius(box)) * (1 + 1e-12) + 1e-9


@settings(max_examples=60, deadline=None)
@given(finite, finite, side, side, angle, st.integers(-4, 4))
def test_half_turns_give_the_same_box(cx: float, cy: float, w: float, h: float, a: float, k: int) -> None:
    box = torch.tensor([cx, cy, w, h, a], dtype=torch.float64)
    turned = box.clone()
    turned[4] += 180.0 * k
    assert _corner_set(box_corners(box)) == _corner_set(box_corners(turned))
    assert float(normalize_angle(turned[4])) == pytest.approx(float(normalize_angle(box[4])), abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(angle)
def test_normalize_angle_range(a: float) -> None:
    value = float(normalize_angle(torch.tensor(a, dtype=torch.float64)))
    assert -90.0 <= value < 90.0
    assert math.isclose(math.remainder(value - a, 180.0), 0.0, abs_tol=1e-9)


def test_normalize_angle_edges() -> None:
    values = normalize_angle(torch.tensor([90.0, -90.0, 270.0, 180.0, 0.0, -270.0]))
    assert values.tolist() == [-90.0, -90.0, -90.0, 0.0, 0.0, -90.0]


def test_angle_difference_wraps() -> None:
    diff = angle_difference(torch.tensor([89.0, -89.0, 10.0]), torch.tensor([-89.0, 89.0, 190.0]))
    assert torch.allclose(diff, torch.tensor([-2.0, 2.0, 0.0]))


def test_area_counts_negative_sides_as_zero() -> None:
    boxes = torch.tensor([[0, 0, 3, 4, 30], [0, 0, -3, 4, 0], [0, 0, 3, 0, 0]], dtype=torch.float32)
    assert box_area(boxes).tolist() == [12.0, 0.0, 0.0]


def test_canonical_boxes_is_a_copy() -> None:
    boxes = torch.tensor([[1.0, 2.0, 3.0, 4.0, 135.0]])
    out = canonical_boxes(boxes)
    assert out[0, 4].item() == -45.0
    assert boxes[0, 4].item() == 135.0


def test_radial_angle_points_away_from_the_centre() -> None:
    cx = torch.tensor([100.0, 200.0, 100.0])
    cy = torch.tensor([200.0, 100.0, 0.0])
    angles = radial_angle(cx, cy, 100.0, 100.0)
    # Below or above the centre the body runs along y (angle 0); to the right along x (-90 == 90).
    assert angles.tolist() == pytest.approx([0.0, -90.0, 0.0], abs=1e-5)


def test_snap_to_radial_turns_only_boxes_away_from_the_centre() -> None:
    boxes = torch.tensor(
        [
            [150.0, 100.0, 10.0, 20.0, 30.0],  # right of the centre (100, 100): h horizontal
            [100.0, 160.0, 10.0, 20.0, 30.0],  # below it: h vertical
            [103.0, 101.0, 10.0, 20.0, 30.0],  # within 0.15 of the radius 100: left alone
        ]
    )
    out = snap_to_radial(boxes, 100.0, 100.0, 100.0)
    assert out[:, :4].equal(boxes[:, :4])
    assert abs(abs(float(out[0, 4])) - 90.0) < 1e-4
    assert abs(float(out[1, 4])) < 1e-4
    assert float(out[2, 4]) == 30.0
    assert float(boxes[0, 4]) == 30.0  # the input is not changed
