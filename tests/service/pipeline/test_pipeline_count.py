"""Counting inside the region of interest (by box centre) and the smoothed count."""

from __future__ import annotations

import numpy as np

from service.config.model import CircleRoi, PolygonRoi
from service.pipeline.count import MedianSmoother, inside_roi


def boxes(*centres: tuple[float, float]) -> np.ndarray:
    return np.array([[x, y, 40, 90, 30] for x, y in centres], dtype=np.float32).reshape(-1, 5)


def test_no_roi_counts_every_box() -> None:
    assert inside_roi(boxes((1, 1), (500, 500)), None).tolist() == [True, True]
    assert inside_roi(boxes(), CircleRoi(cx=0, cy=0, r=1)).shape == (0,)


def test_circle_roi_by_box_centre() -> None:
    roi = CircleRoi(cx=100, cy=100, r=50)
    # centre inside, on the edge, outside (though the box itself overlaps the circle)
    assert inside_roi(boxes((110, 90), (150, 100), (155, 100)), roi).tolist() == [True, True, False]


def test_polygon_roi_by_box_centre() -> None:
    roi = PolygonRoi(points=[(0, 0), (200, 0), (200, 100), (0, 100)])
    assert inside_roi(boxes((10, 10), (199, 99), (100, 150), (-5, 50)), roi).tolist() == [
        True,
        True,
        False,
        False,
    ]
    triangle = PolygonRoi(points=[(0, 0), (100, 0), (0, 100)])
    assert inside_roi(boxes((20, 20), (70, 70)), triangle).tolist() == [True, False]


def test_median_smoother_over_the_window() -> None:
    smoother = MedianSmoother(3)
    assert [smoother.add(c) for c in (4, 10, 4, 5, 5, 0)] == [4.0, 7.0, 4.0, 5.0, 5.0, 5.0]
    assert MedianSmoother(1).add(7) == 7.0
