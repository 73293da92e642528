"""``FrameCollector``: one camera's distinct frames, kept as JPEG files for the site adaptation.

The files (``frame_00000.jpg``, ...) are the adaptation's input (``occupancy adapt --source
FOLDER``). They stay on disk, so a daemon that restarts while collecting goes on from where it was
and one that restarts while adapting starts the adaptation again at once. A frame too like the last
one kept (``models.change.near_duplicate``: an empty room at night, a still scene) is skipped.

With ``burst`` > 1, each frame that the adaptation will hold back for its check
(``models.train.adapt.held_back``) is taken as a burst: it and the next ``burst - 1`` frames offered,
near-duplicates or not; the middle one is kept as the frame and the others, before and after it, go
to ``bursts/frame_NNNNN/-2.jpg``, ``-1.jpg``, ``+1.jpg``, ... (``occupancy adapt --bursts``). The
teacher's counts of the held-back frame are refined across them, so the check that proves a camera
compares SARM's counts with fewer of the teacher's misses and flickers. The set is not full while a
burst is being taken; one cut short by a restart is taken again.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from models.change import near_duplicate, thumbnail
from models.train.adapt import held_back

JPEG_QUALITY = 95
"""What ``occupancy adapt`` keeps its frames at: the teacher labels them, the network trains on them."""


class FrameCollector:
    """Distinct frames in ``folder``, up to ``needed`` of them.

    Args:
        folder: where the frames are written (created; the frames already there count).
        needed: how many frames make a full set.
        min_change: mean grey-level difference of 64x64 thumbnails under which a frame is skipped.
        max_bytes: the set is also full once its files take this many bytes.
        burst: frames of a held-back frame's burst, itself included (1: no bursts).
        holdout: the adaptation's held-back share (which frames get a burst).
        burst_all: every frame gets a burst, not only the held-back ones.
    """

    def __init__(
        self,
        folder: Path,
        *,
        needed: int,
        min_change: float,
        max_bytes: int | None = None,
        burst: int = 1,
        holdout: float = 0.2,
        burst_all: bool = False,
    ) -> None:
        self.folder, self.needed, self.min_change, self.max_bytes = folder, needed, min_change, max_bytes
        self.burst, self.holdout, self.burst_all = burst, holdout, burst_all
        self.bursts = folder / "bursts"
        folder.mkdir(parents=True, exist_ok=True)
        self._files = sorted(folder.glob("frame_*.jpg"))
        self.bytes = sum(path.stat().st_size for path in self._files)
        self.bytes += sum(path.stat().st_size for path in self.bursts.glob("*/*.jpg"))
        self._burst: list[bytes | None] | None = None  # a burst being taken: JPEGs in time order
        self._middle: np.ndarray | None = None  # the thumbnail of its middle frame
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
        if self.in_burst:
            return False
        return self.count >= self.needed or (self.max_bytes is not None and self.bytes >= self.max_bytes)

    @property
    def in_burst(self) -> bool:
        """Whether a held-back frame's burst is being taken (offer the next frames promptly)."""
        return self._burst is not None

    def offer(self, image: np.ndarray) -> bool:
        """Keep ``image`` (``[H, W, 3]`` uint8 BGR, not modified) unless the set is full or it is a
        near-duplicate of the last frame kept (a burst's later frames are always taken); whether it
        was taken."""
        if self._burst is not None:
            if len(self._burst) == self.burst // 2:  # the middle one: the frame the set keeps
                self._middle = thumbnail(image)
            self._burst.append(_jpeg(image))
            if len(self._burst) == self.burst:
                self._close_burst()
            return True
        if self.full:
            return False
        thumb = thumbnail(image)
        if near_duplicate(thumb, self._last, self.min_change):
            self.skipped += 1
            return False
        if self.burst > 1 and (self.burst_all or held_back(self.count, self.holdout)):
            self._burst = [_jpeg(image)]
            return True
        return self._keep(_jpeg(image), thumb)

    def _next_path(self) -> Path:
        number = int(self._files[-1].stem.split("_")[1]) + 1 if self._files else 0
        return self.folder / f"frame_{number:05d}.jpg"

    def _keep(self, jpeg: bytes | None, thumb: np.ndarray) -> bool:
        path = self._next_path()
        if jpeg is None:
            return False
        self._write(jpeg, path)
        self._files.append(path)
        self._last = thumb
        return True

    def _close_burst(self) -> None:
        """The burst's middle frame becomes the set's next frame, the others its burst
        (``bursts/frame_NNNNN/{offset:+d}.jpg``, offsets in frames from it)."""
        assert self._burst is not None
        frames, self._burst = self._burst, None
        middle = len(frames) // 2
        folder = self.bursts / self._next_path().stem
        shutil.rmtree(folder, ignore_errors=True)  # a stale burst of an earlier set
        if self._middle is None or not self._keep(frames[middle], self._middle):
            return
        folder.mkdir(parents=True)
        for offset, jpeg in enumerate(frames, start=-middle):
            if offset and jpeg is not None:
                self._write(jpeg, folder / f"{offset:+d}.jpg")

    def _write(self, jpeg: bytes, path: Path) -> None:
        partial = path.with_suffix(".part")
        partial.write_bytes(jpeg)
        os.replace(partial, path)  # never a half-written frame for the adaptation to read
        self.bytes += len(jpeg)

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
            burst = other.bursts / source.stem
            if burst.is_dir() and self.burst > 1:
                shutil.rmtree(self.bursts / path.stem, ignore_errors=True)
                self.bursts.mkdir(exist_ok=True)
                os.replace(burst, self.bursts / path.stem)
                self.bytes += sum(p.stat().st_size for p in (self.bursts / path.stem).glob("*.jpg"))
        self._last = other._last if self._files else None
        other.clear()

    def clear(self) -> None:
        """Start a fresh set (for the next adaptation)."""
        for path in self._files:
            path.unlink(missing_ok=True)
        shutil.rmtree(self.bursts, ignore_errors=True)
        self._files, self._last, self.bytes, self._burst = [], None, 0, None


def _jpeg(image: np.ndarray) -> bytes | None:
    """``image`` (``[H, W, 3]`` uint8 BGR) as JPEG bytes at ``JPEG_QUALITY``; None if it cannot be."""
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    return jpeg.tobytes() if ok else None
