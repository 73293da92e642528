"""Rotate-and-detect geometry: upright windows cut from a fisheye frame, and boxes mapped back.

In an overhead fisheye image a person stands along the radius, head towards the rim. Turning the
image about the disc centre so that a direction points straight up makes the people in that
direction look upright, as a COCO detector expects. A *sector window* for direction ``theta``
(degrees clockwise from straight up) is a square of side ``R`` whose bottom edge is centred on the
disc centre and whose top edge lies ``R`` away along ``theta``; a *centre window* is a square of
side ``R`` centred on the disc centre, turned by ``theta``, for the people seen from straight above.

A window may be narrower than it is tall (``width`` input pixels for ``size`` rows, the same zoom
both ways): a sector window keeps only the people near its up axis, so its sides matter less.

Each window is described by the affine map from its (network input) pixels to the frame's pixels,
``[2, 3]`` float64: ``frame = M @ (x, y, 1)``; ``cv2.warpAffine`` with ``WARP_INVERSE_MAP`` cuts it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from models.boxes import normalize_angle, radial_angle


@dataclass(frozen=True)
class Disc:
    """The fisheye disc: centre ``(cx, cy)`` and radius in frame pixels."""

    cx: float
    cy: float
    radius: float

    @staticmethod
    def of_frame(width: int, height: int) -> Disc:
        """The disc inscribed in a ``width x height`` frame, centred."""
        return Disc(width / 2.0, height / 2.0, min(width, height) / 2.0)


@dataclass(frozen=True)
class Window:
    """One upright window: ``matrix [2, 3]`` input pixels -> frame pixels; ``theta`` degrees clockwise
    from straight up of the window's up axis; ``sector`` True for a sector window, False for a centre one."""

    matrix: np.ndarray
    theta: float
    sector: bool


def window_matrix(
    disc: Disc, theta_deg: float, side: float, size: int, *, sector: bool, width: int | None = None
) -> np.ndarray:
    """Affine ``[2, 3]`` from a window's input pixels (``width`` wide, default ``size``; ``size`` tall)
    to frame pixels (see the module doc). ``side``: the window's height in frame pixels."""
    width = size if width is None else width
    t = math.radians(theta_deg)
    up = np.array([math.sin(t), -math.cos(t)])  # the window's up direction in the frame
    right = np.array([math.cos(t), math.sin(t)])  # its +x direction
    k = side / size
    centre = np.array([disc.cx, disc.cy]) + (up * side / 2.0 if sector else 0.0)
    # input pixel (x, y) -> centre + right * (x - width/2) * k - up * (y - size/2) * k
    linear = np.stack([right * k, -up * k], axis=1)  # [2, 2], columns: d/dx, d/dy
    offset = centre - linear @ np.array([width / 2.0, size / 2.0])
    return np.concatenate([linear, offset[:, None]], axis=1)


def plan_windows(
    disc: Disc,
    *,
    rotations: int,
    side: float,
    size: int,
    centre_rotations: int = 0,
    width: int | None = None,
    phase: float = 0.0,
) -> list[Window]:
    """``rotations`` sector windows evenly spread from ``phase`` degrees clockwise from straight up,
    then ``centre_rotations`` centre windows (all ``width`` x ``size`` input pixels, ``side`` frame
    pixels tall)."""
    thetas = [phase + 360.0 * i / rotations for i in range(rotations)]
    out = [
        Window(window_matrix(disc, theta, side, size, sector=True, width=width), theta, True)
        for theta in thetas
    ]
    repeat = 90.0 if width in (None, size) else 180.0  # a square repeats every 90 degrees
    for i in range(centre_rotations):
        theta = repeat * i / centre_rotations
        out.append(Window(window_matrix(disc, theta, side, size, sector=False, width=width), theta, False))
    return out


def cut_windows(
    frame_bgr: np.ndarray, windows: list[Window], size: int, width: int | None = None
) -> np.ndarray:
    """``[len(windows), size, width, 3]`` uint8 upright crops of the ``[H, W, 3]`` frame (black
    outside; ``width`` defaults to ``size``), one ``cv2.warpAffine`` each."""
    width = size if width is None else width
    out = np.empty((len(windows), size, width, 3), dtype=np.uint8)
    for i, window in enumerate(windows):
        cv2.warpAffine(
            frame_bgr,
            window.matrix,
            (width, size),
            dst=out[i],
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(0, 0, 0),
        )
    return out


def window_boxes_to_frame(xyxy: np.ndarray, window: Window, disc: Disc, *, radial: bool = True) -> np.ndarray:
    """Upright ``[N, 4]`` ``(x1, y1, x2, y2)`` window boxes -> ``[N, 5]`` ``[cx, cy, w, h, deg]`` frame boxes.

    The centre maps through the window's affine; sides scale by its zoom. With ``radial`` the angle
    is the radial direction at the box's new centre (a person's body runs radially; the box's ``h``
    is its window height, along the body); otherwise it is the window's own rotation.
    """
    m = window.matrix
    k = float(np.hypot(m[0, 0], m[1, 0]))
    cx_w = (xyxy[:, 0] + xyxy[:, 2]) / 2.0
    cy_w = (xyxy[:, 1] + xyxy[:, 3]) / 2.0
    cx = m[0, 0] * cx_w + m[0, 1] * cy_w + m[0, 2]
    cy = m[1, 0] * cx_w + m[1, 1] * cy_w + m[1, 2]
    w = (xyxy[:, 2] - xyxy[:, 0]) * k
    h = (xyxy[:, 3] - xyxy[:, 1]) * k
    if radial:
        angle = radial_angle(torch.from_numpy(cx), torch.from_numpy(cy), disc.cx, disc.cy).numpy()
    else:
        angle = normalize_angle(torch.full((len(cx),), window.theta, dtype=torch.float64)).numpy()
    return np.stack([cx, cy, w, h, angle], axis=1).astype(np.float32)


def in_sector(xyxy: np.ndarray, size: int, half_angle_deg: float, width: int | None = None) -> np.ndarray:
    """``[N]`` bool: the box centre lies within ``half_angle_deg`` of straight up from the window's
    bottom centre (where the disc centre is in a sector window). ``xyxy [N, 4]`` input pixels of a
    window ``size`` tall and ``width`` (default ``size``) wide."""
    width = size if width is None else width
    cx = (xyxy[:, 0] + xyxy[:, 2]) / 2.0 - width / 2.0
    up = size - (xyxy[:, 1] + xyxy[:, 3]) / 2.0
    return np.abs(np.degrees(np.arctan2(cx, up))) <= half_angle_deg


def near_centre(xyxy: np.ndarray, size: int, max_radius: float, width: int | None = None) -> np.ndarray:
    """``[N]`` bool: the box centre lies within ``max_radius`` window pixels of a centre window's
    middle (a window ``size`` tall and ``width``, default ``size``, wide)."""
    width = size if width is None else width
    cx = (xyxy[:, 0] + xyxy[:, 2]) / 2.0 - width / 2.0
    cy = (xyxy[:, 1] + xyxy[:, 3]) / 2.0 - size / 2.0
    return np.hypot(cx, cy) <= max_radius


def clear_of_sides(xyxy: np.ndarray, width: int, margin: float) -> np.ndarray:
    """``[N]`` bool: the box keeps ``margin`` pixels from the left and right edges of a window
    ``width`` input pixels wide. A box
    cut by a side edge holds part of a person who stands mostly in the next window (which sees all
    of them); its centre can still fall in this window's sector and count a second person."""
    return (xyxy[:, 0] >= margin) & (xyxy[:, 2] <= width - margin)
