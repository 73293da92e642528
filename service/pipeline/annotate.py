"""Drawing on output frames: rotated boxes, the region of interest, the count, camera name and time."""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from models.boxes import box_corners
from service.config.model import CircleRoi, PolygonRoi

INSIDE = (60, 220, 60)  # BGR: counted
OUTSIDE = (150, 150, 150)  # BGR: outside the region of interest
ROI_COLOUR = (255, 200, 0)


@dataclass(frozen=True, slots=True)
class Placement:
    """How a source frame sits in the fixed output frame: ``out = original * scale + (dx, dy)``."""

    scale: float
    dx: float
    dy: float
    width: int
    height: int


def fit(original_size: tuple[int, int], out_size: tuple[int, int]) -> Placement:
    """Fit ``(width, height)`` into ``out_size`` keeping the aspect ratio (letterboxed, centred)."""
    (w, h), (ow, oh) = original_size, out_size
    scale = min(ow / w, oh / h)
    return Placement(scale, (ow - w * scale) / 2, (oh - h * scale) / 2, ow, oh)


def compose(image: np.ndarray, placement: Placement, original_size: tuple[int, int]) -> np.ndarray:
    """A new ``[oh, ow, 3]`` frame with ``image`` (any resolution of the source) resized into place."""
    ow, oh = placement.width, placement.height
    tw = min(ow, round(original_size[0] * placement.scale))
    th = min(oh, round(original_size[1] * placement.scale))
    if (tw, th) == (ow, oh):
        if image.shape[0] == oh and image.shape[1] == ow:
            return image.copy()
        return cv2.resize(image, (ow, oh), interpolation=cv2.INTER_LINEAR)
    out = np.zeros((oh, ow, 3), dtype=np.uint8)
    x0, y0 = (ow - tw) // 2, (oh - th) // 2
    out[y0 : y0 + th, x0 : x0 + tw] = cv2.resize(image, (tw, th), interpolation=cv2.INTER_LINEAR)
    return out


def draw(
    out: np.ndarray,
    placement: Placement,
    boxes: np.ndarray,
    counted: np.ndarray,
    count: int | None,
    name: str,
    roi: CircleRoi | PolygonRoi | None,
    timestamp: float | None = None,
    raw: int | None = None,
) -> np.ndarray:
    """Draw in place on ``out`` (and return it).

    Args:
        out: ``[H, W, 3]`` uint8 BGR output frame.
        placement: original pixels -> output pixels.
        boxes: ``[N, 5]`` ``[cx, cy, w, h, deg]`` in original pixels.
        counted: ``[N]`` bool, True for boxes inside the region of interest.
        count: the headline number, ``NAME  N people`` (None before the first detection); the
            pipeline passes the smoothed count rounded, the number the web pages show big.
        name: camera name; ``timestamp``: wall-clock seconds shown as local time (now when None).
        raw: the raw count of the pass whose boxes are drawn, shown as ``raw M`` after the time
            (left out when None).
    """
    s, dx, dy = placement.scale, placement.dx, placement.dy
    thickness = max(1, round(out.shape[0] / 400))
    if roi is not None:
        if isinstance(roi, CircleRoi):
            centre = (round(roi.cx * s + dx), round(roi.cy * s + dy))
            cv2.circle(out, centre, round(roi.r * s), ROI_COLOUR, thickness, cv2.LINE_AA)
        else:
            pts = np.asarray(roi.points, dtype=np.float32) * s + np.array([dx, dy], dtype=np.float32)
            cv2.polylines(out, [pts.round().astype(np.int32)], True, ROI_COLOUR, thickness, cv2.LINE_AA)
    if len(boxes):
        corners = box_corners(torch.from_numpy(np.ascontiguousarray(boxes, dtype=np.float32))).numpy()
        corners = (corners * s + np.array([dx, dy], dtype=np.float32)).round().astype(np.int32)  # [N, 4, 2]
        for quad, inside in zip(corners, counted, strict=True):
            colour = INSIDE if inside else OUTSIDE
            cv2.polylines(out, [quad], True, colour, thickness, cv2.LINE_AA)
    label = f"{name}  {'-' if count is None else count} people"
    stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(timestamp if timestamp else time.time()))
    if raw is not None:
        stamp += f"  raw {raw}"
    font_scale = max(0.4, out.shape[0] / 1400)
    for row, text in enumerate((label, stamp)):
        org = (10, round((row + 1) * 30 * font_scale / 0.7))
        cv2.putText(
            out, text, org, cv2.FONT_HERSHEY_SIMPLEX, font_scale, (0, 0, 0), thickness + 2, cv2.LINE_AA
        )
        cv2.putText(
            out, text, org, cv2.FONT_HERSHEY_SIMPLEX, font_scale, (255, 255, 255), thickness, cv2.LINE_AA
        )
    return out
