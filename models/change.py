"""How much a frame changed: a 64x64 grey thumbnail and a contrast-scaled mean difference.

One measure for the two places that ask "did the picture change?": the site adaptation keeps only
frames that differ from the last one kept (``models.train.adapt``, ``service.adaptation``), and the
detection loop carries a camera's count while its picture stands still (``service.pipeline.detect``).
"""

from __future__ import annotations

import cv2
import numpy as np


def thumbnail(image: np.ndarray) -> np.ndarray:
    """``[64, 64]`` float32 grey levels of a ``[H, W, 3]`` uint8 BGR frame, for near-duplicate tests."""
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return cv2.resize(grey, (64, 64), interpolation=cv2.INTER_AREA).astype(np.float32)


LIT_CONTRAST = 64.0
"""Grey-level standard deviation of a lit room's ``thumbnail``: ``min_change`` is in grey levels at it."""
FLAT_CONTRAST = 12.0
"""Under this contrast a thumbnail is flat (a dark, empty room): its changes are scaled up no further."""


def near_duplicate(thumb: np.ndarray, last: np.ndarray | None, min_change: float) -> bool:
    """Whether ``thumb`` differs from ``last`` (both ``thumbnail``s) by under ``min_change`` grey levels
    on average, at a lit room's contrast: the changes of a dim frame are scaled up by ``LIT_CONTRAST``
    over its contrast (at most ``LIT_CONTRAST / FLAT_CONTRAST``), so people moving in a dark room are
    change (darkened office frames differ by 1.0-1.4 grey levels, the same frames lit by 3.5-6.1)."""
    if last is None:
        return False
    scale = max(LIT_CONTRAST / max(float(last.std()), FLAT_CONTRAST), 1.0)
    return float(np.abs(thumb - last).mean()) * scale < min_change
