"""Annotation: boxes drawn where they are, letterboxing keeps the geometry, text drawn."""

from __future__ import annotations

import numpy as np

from service.config.model import CircleRoi
from service.pipeline.annotate import INSIDE, OUTSIDE, compose, draw, fit


def test_boxes_are_drawn_at_their_place_in_the_scaled_output() -> None:
    original = (800, 800)
    placement = fit(original, (400, 400))
    image = np.zeros((400, 400, 3), np.uint8)  # working resolution 400 (scale 2)
    out = compose(image, placement, original)
    assert out.shape == (400, 400, 3) and out is not image
    boxes = np.array([[400, 400, 100, 200, 0], [700, 100, 40, 40, 45]], np.float32)  # original pixels
    draw(out, placement, boxes, np.array([True, False]), 1, "Lobby", None)
    # first box: centre (200, 200) in output, 50 x 100: its left edge at x=175 between y=150..250
    b, g, r = (int(v) for v in out[200, 175])
    assert g > 150 and b < 100 and r < 100  # green (anti-aliased) edge
    assert tuple(out[200, 200]) == (0, 0, 0)  # inside the box nothing drawn
    # second box (not counted) drawn in grey around (350, 50), away from the label
    right = out[:, 250:].astype(int)
    grey = (right[..., 0] == right[..., 1]) & (right[..., 1] == right[..., 2]) & (right[..., 0] > 60)
    ys, xs = np.nonzero(grey)
    assert abs(xs.mean() + 250 - 350) < 3 and abs(ys.mean() - 50) < 3
    assert OUTSIDE[0] == OUTSIDE[1] == OUTSIDE[2] and INSIDE[1] > 150
    assert out[:40, :200].any()  # the label


def test_a_frame_of_another_size_is_letterboxed_into_the_fixed_output() -> None:
    placement = fit((200, 100), (400, 400))
    assert placement.scale == 2.0 and placement.dy == 100
    out = compose(np.full((100, 200, 3), 255, np.uint8), placement, (200, 100))
    assert out.shape == (400, 400, 3)
    assert out[50, 200].tolist() == [0, 0, 0] and out[200, 200].tolist() == [255, 255, 255]


def test_roi_outline_is_drawn() -> None:
    placement = fit((400, 400), (400, 400))
    out = compose(np.zeros((400, 400, 3), np.uint8), placement, (400, 400))
    draw(
        out,
        placement,
        np.zeros((0, 5), np.float32),
        np.zeros(0, bool),
        None,
        "x",
        CircleRoi(cx=200, cy=200, r=150),
    )
    assert out[200, 350].any() and not out[200, 200].any()
