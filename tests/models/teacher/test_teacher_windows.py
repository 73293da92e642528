"""Rotate-and-detect geometry: windows cut from a frame and boxes mapped back (no network)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from models.boxes import box_corners
from models.teacher.windows import (
    Disc,
    Window,
    cut_windows,
    in_sector,
    near_centre,
    plan_windows,
    window_boxes_to_frame,
    window_matrix,
)

DISC = Disc(500.0, 400.0, 380.0)


def _apply(m: np.ndarray, x: float, y: float) -> np.ndarray:
    return m[:, :2] @ np.array([x, y]) + m[:, 2]


@pytest.mark.parametrize("theta", [0.0, 37.5, 90.0, 200.0, 315.0])
def test_sector_window_stands_on_the_centre_and_reaches_the_rim(theta: float) -> None:
    m = window_matrix(DISC, theta, side=380.0, size=416, sector=True)
    t = math.radians(theta)
    np.testing.assert_allclose(_apply(m, 208, 416), [500, 400], atol=1e-9)  # bottom middle: the centre
    rim = [500 + 380 * math.sin(t), 400 - 380 * math.cos(t)]
    np.testing.assert_allclose(_apply(m, 208, 0), rim, atol=1e-9)  # top middle: on the rim
    np.testing.assert_allclose(np.hypot(m[0, 0], m[1, 0]), 380 / 416)  # zoom


def test_centre_window_is_centred() -> None:
    m = window_matrix(DISC, 30.0, side=200.0, size=416, sector=False)
    np.testing.assert_allclose(_apply(m, 208, 208), [500, 400], atol=1e-9)


def test_plan_windows_spreads_rotations_and_adds_centre_windows() -> None:
    windows = plan_windows(DISC, rotations=24, side=380.0, size=416, centre_rotations=2)
    assert [w.theta for w in windows[:24]] == [15.0 * i for i in range(24)]
    assert [w.sector for w in windows] == [True] * 24 + [False] * 2
    assert [w.theta for w in windows[24:]] == [0.0, 45.0]


@pytest.mark.parametrize("theta", [20.0, 135.0, 250.0])
def test_a_bar_found_in_its_window_maps_back_to_where_it_was_drawn(theta: float) -> None:
    """Draw a radial bar in the frame, cut the window turned towards it, box the bar there by
    thresholding, map that upright box back: it is the drawn box, with the radial angle."""
    t = math.radians(theta)
    centre = np.array([500.0, 400.0]) + 220.0 * np.array([math.sin(t), -math.cos(t)])
    drawn = torch.tensor([[centre[0], centre[1], 40.0, 120.0, theta]], dtype=torch.float64)
    frame = np.zeros((800, 1000, 3), np.uint8)
    cv2.fillPoly(frame, [np.round(box_corners(drawn)[0].numpy()).astype(np.int32)], (255, 255, 255))
    window = Window(window_matrix(DISC, theta, 380.0, 416, sector=True), theta, True)
    crop = cut_windows(frame, [window], 416)[0]
    ys, xs = np.nonzero(crop[..., 0] > 127)
    upright = np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], dtype=np.float64)
    got = window_boxes_to_frame(upright, window, DISC)[0]
    np.testing.assert_allclose(got[:2], centre, atol=2.0)
    np.testing.assert_allclose(got[2:4], [40.0, 120.0], atol=3.0)
    assert abs((got[4] - theta + 90.0) % 180.0 - 90.0) < 1.0
    assert in_sector(upright, 416, 2.0)[0]  # straight up in its own window


def test_window_angle_instead_of_radial() -> None:
    window = plan_windows(DISC, rotations=8, side=380.0, size=416)[3]  # 135 degrees
    box = np.array([[100.0, 50.0, 140.0, 150.0]])  # left of the window's axis: radial angle differs
    radial = window_boxes_to_frame(box, window, DISC)[0, 4]
    own = window_boxes_to_frame(box, window, DISC, radial=False)[0, 4]
    assert own == pytest.approx(-45.0)
    assert abs(radial - own) > 5.0


def test_sector_and_centre_filters() -> None:
    boxes = np.array(
        [
            [198.0, 100.0, 218.0, 200.0],  # straight up from the bottom middle
            [300.0, 300.0, 340.0, 380.0],  # far to the right of the axis
            [20.0, 380.0, 60.0, 410.0],  # low on the left
            [190.0, 190.0, 226.0, 226.0],  # the middle of the window, straight up too
        ]
    )
    assert in_sector(boxes, 416, 15.0).tolist() == [True, False, False, True]
    assert near_centre(boxes, 416, 40.0).tolist() == [False, False, False, True]


@pytest.mark.parametrize("theta", [0.0, 50.0, 230.0])
def test_a_narrow_sector_window_stands_on_the_centre_with_the_same_zoom_both_ways(theta: float) -> None:
    m = window_matrix(DISC, theta, side=380.0, size=416, sector=True, width=256)
    t = math.radians(theta)
    np.testing.assert_allclose(_apply(m, 128, 416), [500, 400], atol=1e-9)  # bottom middle: the centre
    rim = [500 + 380 * math.sin(t), 400 - 380 * math.cos(t)]
    np.testing.assert_allclose(_apply(m, 128, 0), rim, atol=1e-9)  # top middle: on the rim
    k = 380 / 416
    np.testing.assert_allclose([np.hypot(*m[:, 0]), np.hypot(*m[:, 1])], [k, k])
    half_width = np.hypot(*(_apply(m, 0, 416) - np.array([500.0, 400.0])))
    assert half_width == pytest.approx(128 * k)  # 256 input pixels wide, at that zoom


def test_plan_windows_turns_the_sector_windows_by_the_phase_and_not_the_centre_ones() -> None:
    windows = plan_windows(DISC, rotations=24, side=380.0, size=416, centre_rotations=2, phase=7.5)
    assert [w.theta for w in windows[:24]] == [7.5 + 15.0 * i for i in range(24)]
    assert [w.theta for w in windows[24:]] == [0.0, 45.0]
    narrow = plan_windows(DISC, rotations=4, side=380.0, size=416, centre_rotations=2, width=256)
    assert [w.theta for w in narrow[4:]] == [0.0, 90.0]  # an oblong repeats every 180 degrees
    assert cut_windows(np.zeros((800, 1000, 3), np.uint8), narrow, 416, 256).shape == (6, 416, 256, 3)


def test_filters_of_a_narrow_window_measure_from_its_own_middle() -> None:
    boxes = np.array([[118.0, 100.0, 138.0, 200.0], [198.0, 100.0, 218.0, 200.0]])  # x centres 128, 208
    assert in_sector(boxes, 416, 15.0, width=256).tolist() == [True, False]
    middle = np.array([[118.0, 198.0, 138.0, 218.0]])
    assert near_centre(middle, 416, 5.0, width=256).tolist() == [True]
    assert not near_centre(middle, 416, 5.0)[0]  # in a square window its middle is x = 208


@pytest.mark.parametrize("width", [416, 256])
def test_a_bar_in_a_window_of_either_width_maps_back_where_it_was_drawn(width: int) -> None:
    theta = 135.0
    t = math.radians(theta)
    centre = np.array([500.0, 400.0]) + 220.0 * np.array([math.sin(t), -math.cos(t)])
    drawn = torch.tensor([[centre[0], centre[1], 40.0, 120.0, theta]], dtype=torch.float64)
    frame = np.zeros((800, 1000, 3), np.uint8)
    cv2.fillPoly(frame, [np.round(box_corners(drawn)[0].numpy()).astype(np.int32)], (255, 255, 255))
    window = Window(window_matrix(DISC, theta, 380.0, 416, sector=True, width=width), theta, True)
    crop = cut_windows(frame, [window], 416, width)[0]
    ys, xs = np.nonzero(crop[..., 0] > 127)
    upright = np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], dtype=np.float64)
    got = window_boxes_to_frame(upright, window, DISC)[0]
    np.testing.assert_allclose(got[:2], centre, atol=2.0)
    np.testing.assert_allclose(got[2:4], [40.0, 120.0], atol=3.0)
