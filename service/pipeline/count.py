"""The count: boxes inside the region of interest (by box centre), and its running median."""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np

from service.config.model import CircleRoi, PolygonRoi


def inside_roi(boxes: np.ndarray, roi: CircleRoi | PolygonRoi | None) -> np.ndarray:
    """Which boxes have their centre inside ``roi``.

    Args:
        boxes: ``[N, 5]`` float boxes ``[cx, cy, w, h, deg]`` in original pixels.
        roi: the region in original pixels; None keeps every box.

    Returns:
        ``[N]`` bool mask (a point on the boundary is inside).
    """
    n = boxes.shape[0]
    if roi is None or n == 0:
        return np.ones(n, dtype=bool)
    cx, cy = boxes[:, 0].astype(np.float64), boxes[:, 1].astype(np.float64)
    if isinstance(roi, CircleRoi):
        return np.asarray((cx - roi.cx) ** 2 + (cy - roi.cy) ** 2 <= roi.r**2)
    polygon = np.asarray(roi.points, dtype=np.float32).reshape(-1, 1, 2)
    return np.array(
        [
            cv2.pointPolygonTest(polygon, (float(x), float(y)), False) >= 0
            for x, y in zip(cx, cy, strict=True)
        ],
        dtype=bool,
    )


class MedianSmoother:
    """Median of the last ``window`` counts (``window`` 1 gives the count itself)."""

    def __init__(self, window: int) -> None:
        self._values: deque[int] = deque(maxlen=max(1, window))

    def add(self, count: int) -> float:
        self._values.append(count)
        return float(np.median(np.fromiter(self._values, dtype=np.float64, count=len(self._values))))
