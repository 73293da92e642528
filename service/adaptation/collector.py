"""``FrameCollector``: one camera's distinct frames, kept as JPEG files for the site adaptation.

The files (``frame_00000.jpg``, ...) are the adaptation's input (``occupancy adapt --source
FOLDER``). They stay on disk, so a daemon that restarts while collecting goes on from where it was
and one that restarts while adapting starts the adaptation again at once. A frame too like the last
one kept (``models.train.adapt.near_duplicate``: an empty room at night, a still scene) is skipped.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from models.train.adapt import near_duplicate, thumbnail

JPEG_QUALITY = 95
"""What ``occupancy adapt`` keeps its frames at: the teacher labels them, the network trains on them."""


class FrameCollector:
    """Distinct frames in ``folder``, up to ``needed`` of them.

    Args:
        folder: where the frames are written (created; the frames already there count).
        needed: how many frames make a full set.
        min_change: mean grey-level difference of 64x64 thumbnails under which a frame is skipped.
        max_bytes: the set is also full once its files take this many bytes.
    """

    def __init__(self, folder: Path, *, needed: int, min_change: float, max_bytes: int | None = None) -> None:
        self.folder, self.needed, self.min_change, self.max_bytes = folder, needed, min_change, max_bytes
        folder.mkdir(parents=True, exist_ok=True)
        self._files = sorted(folder.glob("frame_*.jpg"))
        self.bytes = sum(path.stat().st_size for path in self._files)
        self._last: np.ndarray | None = None
        if self._files:
            image = cv2.imread(str(self._files[-1]), cv2.IMREAD_COLOR)
            self._last = thumbnail(image) if image is not None else None
        self.skipped = 0

    @property
    def count(self) -> int:
        return len(self._files)

    @property
    def full(self) -> bool:
        return self.count >= self.needed or (self.max_bytes is not None and self.bytes >= self.max_bytes)

    def offer(self, image: np.ndarray) -> bool:
        """Keep ``image`` (``[H, W, 3]`` uint8 BGR, not modified) unless the set is full or it is a
        near-duplicate of the last frame kept; whether it was kept."""
        if self.full:
            return False
        thumb = thumbnail(image)
        if near_duplicate(thumb, self._last, self.min_change):
            self.skipped += 1
            return False
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            return False
        number = int(self._files[-1].stem.split("_")[1]) + 1 if self._files else 0
        path = self.folder / f"frame_{number:05d}.jpg"
        partial = path.with_suffix(".part")
        partial.write_bytes(jpeg.tobytes())
        os.replace(partial, path)  # never a half-written frame for the adaptation to read
        self._files.append(path)
        self.bytes += len(jpeg)
        self._last = thumb
        return True

    def take_from(self, other: FrameCollector) -> None:
        """Move ``other``'s frames (collected while this set was being adapted) into this set after
        its own, as many as still fit; ``other`` is left empty."""
        for source in other._files:
            if self.full:
                source.unlink(missing_ok=True)
                continue
            number = int(self._files[-1].stem.split("_")[1]) + 1 if self._files else 0
            path = self.folder / f"frame_{number:05d}.jpg"
            os.replace(source, path)
            self._files.append(path)
            self.bytes += path.stat().st_size
        self._last = other._last if self._files else None
        other._files, other._last, other.bytes = [], None, 0

    def clear(self) -> None:
        """Start a fresh set (for the next adaptation)."""
        for path in self._files:
            path.unlink(missing_ok=True)
        self._files, self._last, self.bytes = [], None, 0
