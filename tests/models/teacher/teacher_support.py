"""Helpers for the teacher tests: the shipped upright test image and fisheye frames built from it;
the real frames' folder (``real_dir``, from ``tests/support/real_data.py``: skips when absent)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))

from real_data import real_dir  # noqa: F401 - a fixture, exported to conftest.py

DATA = Path(__file__).resolve().parent / "data"
ASTRONAUT = DATA / "astronaut.jpg"
ASTRONAUT_BOX = np.array([10.3, 11.2, 295.9, 413.1])
"""NanoDet's person box on ``astronaut.jpg`` (x1, y1, x2, y2), recorded when the file was made."""


def centred_astronaut() -> tuple[np.ndarray, np.ndarray]:
    """The 416x416 test image shifted so the person's box is centred left-right; the shifted box."""
    image = cv2.imread(str(ASTRONAUT))
    shift = 208.0 - (ASTRONAUT_BOX[0] + ASTRONAUT_BOX[2]) / 2.0
    moved = cv2.warpAffine(image, np.float32([[1, 0, shift], [0, 1, 0]]), (416, 416))
    return moved, ASTRONAUT_BOX + np.array([shift, 0.0, shift, 0.0])


def person_in_fisheye(
    theta_deg: float, size: int = 1024, scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """A black ``size x size`` frame with the test person standing radially in direction
    ``theta_deg`` (clockwise from straight up), feet towards the centre; and the expected box
    ``[cx, cy, w, h, deg]`` in frame pixels, worked out here independently of ``models.teacher``.

    The upright image fills the square of side ``size / 2`` that stands on the frame centre and
    reaches the rim in that direction; with ``scale`` the person in it is shrunk about the square's
    middle first (0.6: a person narrow enough for a window 0.6 times as wide as it is tall).
    """
    window, box = centred_astronaut()
    if scale != 1.0:
        shrink = np.float32([[scale, 0, 208 * (1 - scale)], [0, scale, 208 * (1 - scale)]])
        window = cv2.warpAffine(window, shrink, (416, 416))
        box = (box - 208.0) * scale + 208.0
    t = math.radians(theta_deg)
    up = np.array([math.sin(t), -math.cos(t)])
    right = np.array([math.cos(t), math.sin(t)])
    k = (size / 2.0) / 416.0
    centre = np.array([size / 2.0, size / 2.0])

    def to_frame(x: float, y: float) -> np.ndarray:
        return centre + right * (x - 208.0) * k + up * (416.0 - y) * k

    src = np.float32([[0, 0], [416, 0], [0, 416]])
    dst = np.float32([to_frame(0, 0), to_frame(416, 0), to_frame(0, 416)])
    frame = cv2.warpAffine(window, cv2.getAffineTransform(src, dst), (size, size))
    cx, cy = to_frame((box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0)
    angle = (theta_deg + 90.0) % 180.0 - 90.0
    expected = np.array([cx, cy, (box[2] - box[0]) * k, (box[3] - box[1]) * k, angle])
    return frame, expected
