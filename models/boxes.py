"""The one definition of the rotated-box convention used everywhere in this project.

A box is ``[cx, cy, w, h, angle]`` (the CEPDOF / HABBOF / MW-R convention):

* ``cx, cy`` - centre in image pixels (x to the right, y down);
* ``w, h``   - side lengths in pixels; ``h`` is the side along the person's body, which in an
  overhead fisheye image runs radially from the image centre;
* ``angle``  - degrees, clockwise on screen (y down), by which the upright box (``w`` along x,
  ``h`` along y) is turned about its centre.

A box and the same box turned by 180 degrees cover the same pixels and are equal: the angle is
periodic with period 180 degrees (``normalize_angle`` maps it into ``[-90, 90)``).
"""

from __future__ import annotations

import math

import torch

BOX_DIM = 5
"""Number of numbers per box: ``cx, cy, w, h, angle``."""

ANGLE_PERIOD_DEG = 180.0
"""A box turned by this many degrees is the same box."""


def normalize_angle(angle_deg: torch.Tensor) -> torch.Tensor:
    """Map angles in degrees (any shape) into the canonical range ``[-90, 90)``."""
    return torch.remainder(angle_deg + ANGLE_PERIOD_DEG / 2, ANGLE_PERIOD_DEG) - ANGLE_PERIOD_DEG / 2


def angle_difference(a_deg: torch.Tensor, b_deg: torch.Tensor) -> torch.Tensor:
    """Smallest signed difference ``a - b`` modulo 180 degrees, in ``[-90, 90)`` (broadcasts)."""
    return normalize_angle(a_deg - b_deg)


def box_corners(boxes: torch.Tensor) -> torch.Tensor:
    """Corners of rotated boxes.

    Args:
        boxes: ``[..., 5]`` boxes ``[cx, cy, w, h, degrees clockwise]``.

    Returns:
        ``[..., 4, 2]`` corner ``(x, y)`` in pixels, in a consistent winding order (clockwise on
        screen, counter-clockwise in a y-up frame): top-left, top-right, bottom-right, bottom-left of
        the upright box, turned by the angle.
    """
    cx, cy, w, h, a = boxes.unbind(-1)
    rad = a * (math.pi / 180.0)
    cos, sin = torch.cos(rad), torch.sin(rad)
    half_w, half_h = w / 2, h / 2
    # Offsets of the upright box's corners, then turned clockwise on screen (y down):
    # x' = x cos - y sin, y' = x sin + y cos.
    sx = torch.stack([-half_w, half_w, half_w, -half_w], dim=-1)
    sy = torch.stack([-half_h, -half_h, half_h, half_h], dim=-1)
    x = cx.unsqueeze(-1) + sx * cos.unsqueeze(-1) - sy * sin.unsqueeze(-1)
    y = cy.unsqueeze(-1) + sx * sin.unsqueeze(-1) + sy * cos.unsqueeze(-1)
    return torch.stack([x, y], dim=-1)


def box_area(boxes: torch.Tensor) -> torch.Tensor:
    """Area in square pixels of ``[..., 5]`` boxes -> ``[...]`` (negative sides count as zero)."""
    return boxes[..., 2].clamp(min=0) * boxes[..., 3].clamp(min=0)


def bounding_radius(boxes: torch.Tensor) -> torch.Tensor:
    """Radius of the circle about the centre that encloses each box: ``[..., 5]`` -> ``[...]``."""
    return 0.5 * torch.hypot(boxes[..., 2], boxes[..., 3])


def canonical_boxes(boxes: torch.Tensor) -> torch.Tensor:
    """The same ``[..., 5]`` boxes with the angle normalised into ``[-90, 90)`` (a new tensor)."""
    out = boxes.clone()
    out[..., 4] = normalize_angle(boxes[..., 4])
    return out


RADIAL_MIN_RADIUS = 0.15
"""Boxes whose centre lies within this fraction of the disc radius of the centre keep their own
angle: under the camera a person's box has no radial direction to follow."""


def snap_to_radial(
    boxes: torch.Tensor,
    centre_x: float,
    centre_y: float,
    disc_radius: float,
    min_radius: float = RADIAL_MIN_RADIUS,
) -> torch.Tensor:
    """``[N, 5+]`` boxes with the angle of every box beyond ``min_radius * disc_radius`` from the
    centre set to its ``radial_angle`` (a new tensor; other columns kept).

    In an overhead fisheye image a standing or sitting person's body runs radially, which is how
    CEPDOF, HABBOF and MW-R draw their boxes; the predicted angle of a box away from the centre is
    noisier than that geometry (on the rendered validation frames AP rose 0.221 -> 0.228, on the
    real sparse frames 0.164 -> 0.203, with ``sarm-nanodet-v2``). Centre, radius: input pixels.
    """
    out = boxes.clone()
    far = torch.hypot(boxes[:, 0] - centre_x, boxes[:, 1] - centre_y) > min_radius * disc_radius
    out[far, 4] = radial_angle(boxes[far, 0], boxes[far, 1], centre_x, centre_y).to(boxes.dtype)
    return out


def radial_angle(cx: torch.Tensor, cy: torch.Tensor, centre_x: float, centre_y: float) -> torch.Tensor:
    """Box angle (degrees clockwise) whose ``h`` side points from the image centre to ``(cx, cy)``.

    In an overhead fisheye image people stand radially, so this is the expected angle of a box at a
    given place; ``[...]`` -> ``[...]`` in ``[-90, 90)``.
    """
    # The upright box's h axis is +y (down); turning it clockwise by a gives (-sin a, cos a).
    dx, dy = cx - centre_x, cy - centre_y
    return normalize_angle(torch.rad2deg(torch.atan2(-dx, dy)))
