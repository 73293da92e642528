"""Frames for the offline commands (``detect``, ``label``, ``adapt``) from images, folders, globs,
video files or a camera URL, each with the name its results are filed under.

Names: an image keeps its file stem; a video's frames are ``frame_NNNNNN`` (the frame index, six
digits, as ``occupancy synth --video`` names them), prefixed with ``<video stem>_`` when
``prefix_videos`` (several inputs must not collide); a camera's are ``<prefix>capture_NNNNNN``.
Inputs are checked up front (``UsageError`` naming the input) so a typo fails before any work.
Decoding goes through the daemon's own streams (``service.sources``), with its timeouts.
"""

from __future__ import annotations

import glob
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.config.model import CameraConfig
from service.errors import SourceError, UsageError
from service.sources.kinds import SourceKind, is_live, list_images, source_kind
from service.sources.redact import redact_url
from service.sources.streams import open_stream

NO_SCALING = 1 << 16
"""``work_side`` that keeps every frame at its own size."""


@dataclass(frozen=True)
class FrameInput:
    """One checked input: ``source`` as given, its ``kind``, and for images the files in order."""

    source: str
    kind: SourceKind
    images: tuple[Path, ...] = ()


def check_inputs(sources: Sequence[str]) -> list[FrameInput]:
    """Each input classified and checked to exist; ``UsageError`` for the first bad one. A folder's
    or glob's images are taken in natural order (``natural_key``), as a camera wrote them."""
    out = []
    for source in sources:
        kind = source_kind(source)
        if kind is SourceKind.IMAGES:
            if not glob.has_magic(source) and not Path(source).exists():
                raise UsageError(f"{source}: no such file or folder")
            files = list_images(source)
            if not files:
                raise UsageError(f"{source}: no image files there")
            out.append(FrameInput(source, kind, tuple(files)))
        elif kind is SourceKind.FILE:
            if not Path(source).is_file():
                raise UsageError(f"{source}: no such file or folder")
            _probe(source)
            out.append(FrameInput(source, kind))
        else:
            out.append(FrameInput(source, kind))
    return out


def _probe(path: str) -> None:
    """``UsageError`` unless PyAV opens ``path`` and finds a video stream in it."""
    import av

    try:
        with av.open(path) as container:
            if not container.streams.video:
                raise UsageError(f"{path}: no video stream in the file")
    except av.error.FFmpegError as err:
        raise UsageError(f"{path}: not a readable video or image ({err.strerror or err})") from None


def iter_frames(
    inputs: Sequence[FrameInput],
    *,
    every: int = 1,
    frames: int | None = None,
    interval_s: float = 0.0,
    prefix_videos: bool = False,
) -> Iterator[tuple[str, np.ndarray]]:
    """``(name, [H, W, 3] uint8 BGR)`` for every image, every ``every``-th frame of each video, and
    ``frames`` frames (default 1) ``interval_s`` apart from each camera URL.

    Raises ``UsageError`` for an image, video or camera that cannot be opened or read (credentials
    removed from the message).
    """
    for item in inputs:
        try:
            yield from _frames_of(item, every, frames, interval_s, prefix_videos)
        except SourceError as err:
            raise UsageError(f"{redact_url(item.source)}: {err}") from None


def _frames_of(
    item: FrameInput, every: int, frames: int | None, interval_s: float, prefix_videos: bool
) -> Iterator[tuple[str, np.ndarray]]:
    import cv2

    prefix = f"{Path(item.source).stem}_" if prefix_videos else ""
    if item.kind is SourceKind.IMAGES:
        for path in item.images:
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise UsageError(f"{path}: cannot read the image (not an image, or corrupt)")
            yield path.stem, image
    elif is_live(item.kind):
        yield from _capture(item, frames or 1, interval_s, prefix)
    else:
        stream = open_stream(CameraConfig(id="input", source=item.source), item.kind, NO_SCALING)
        try:
            for index, (image, _size, _t) in enumerate(stream.frames()):
                if index % every == 0:
                    yield f"{prefix}frame_{index:06d}", image
        finally:
            stream.close()


def _capture(
    item: FrameInput, count: int, interval_s: float, prefix: str
) -> Iterator[tuple[str, np.ndarray]]:
    """``count`` frames of a live camera, the first at once, then one each ``interval_s`` seconds."""
    stream = open_stream(CameraConfig(id="input", source=item.source), item.kind, NO_SCALING)
    taken, due = 0, 0.0
    try:
        for image, _size, _t in stream.frames():
            now = time.monotonic()
            if now < due:
                continue
            yield f"{prefix}capture_{taken:06d}", image
            taken += 1
            if taken >= count:
                return
            due = time.monotonic() + interval_s
    finally:
        stream.close()
    if taken < count:
        raise SourceError(f"the stream ended after {taken} of {count} frames")
