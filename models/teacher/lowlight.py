"""Low-light input for the teacher: a dim frame is smoothed and brightened before windows are cut.

The teacher's upright detector was trained on lit photographs. On a dim, noisy frame it misses
people; brightening alone amplifies the sensor noise with them, so the frame is first smoothed
(Gaussian, ``BLUR`` pixels) and then scaled so its 99th brightness percentile reaches
``TARGET_P99``. Frames already that bright (a gain under ``MIN_GAIN``) are left alone.

Measured on the labelled real frames darkened by ``models.teacher.measure.darken`` (``python -m
models.teacher.measure --detector teacher --dark``, and ``--no-low-light`` for the plain teacher),
AP50 and count error a frame: office 0.670 -> 0.824, 1.67 -> 1.00; sparse rooms 0.738 -> 0.852,
2.5 -> 1.0; the crowded hall 0.472 -> 0.579, 49 -> 31. The lit frames score the same (their gain is
under ``MIN_GAIN``). Smoothing matters: brightening alone gave office 0.754, sparse 0.747.
"""

from __future__ import annotations

import cv2
import numpy as np

TARGET_P99 = 200.0
"""Grey level the brightest 1% of a dim frame is brought to."""
MIN_GAIN = 1.5
"""A frame that would need less gain than this is lit: left alone."""
MAX_GAIN = 8.0
"""At most this much brighter (a black frame stays black, not noise)."""
BLUR = 5
"""Side in pixels of the Gaussian smoothing before the gain."""
PROBE_SIDE = 128
"""Side of the small copy the brightness is read from."""


def brightness(frame_bgr: np.ndarray, percentile: float) -> float:
    """The ``percentile`` grey level (0-255) of a ``[H, W, 3]`` uint8 BGR frame, read from a
    ``PROBE_SIDE`` x ``PROBE_SIDE`` copy."""
    small = cv2.resize(frame_bgr, (PROBE_SIDE, PROBE_SIDE), interpolation=cv2.INTER_AREA)
    return float(np.percentile(cv2.cvtColor(small, cv2.COLOR_BGR2GRAY), percentile))


def low_light_gain(frame_bgr: np.ndarray) -> float:
    """The gain that brings a ``[H, W, 3]`` uint8 BGR frame's 99th grey percentile to ``TARGET_P99``
    (at most ``MAX_GAIN``)."""
    return min(TARGET_P99 / max(brightness(frame_bgr, 99), 1.0), MAX_GAIN)


def brighten_dim(frame_bgr: np.ndarray) -> np.ndarray:
    """``frame_bgr`` smoothed and brightened when it is dim (gain at least ``MIN_GAIN``), else the
    same array (no copy). ``[H, W, 3]`` uint8 BGR in and out, same size."""
    gain = low_light_gain(frame_bgr)
    if gain < MIN_GAIN:
        return frame_bgr
    return cv2.convertScaleAbs(cv2.GaussianBlur(frame_bgr, (BLUR, BLUR), 0), alpha=gain)
