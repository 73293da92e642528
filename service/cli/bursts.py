"""Bursts of consecutive frames for ``occupancy label --burst``: a few frames in a row, then a pause.

An image folder or glob (natural order) and a video file: a burst of ``burst`` consecutive frames
starts every ``every``-th frame (``every >= burst``; the last burst may be shorter). A camera URL:
``count`` bursts of ``burst`` frames read at the camera's rate, a burst starting ``interval_s``
seconds after the previous one ended. Frames are named as ``service.cli.frames`` names them (camera
frames ``<prefix>capture_NNNNNN``, counted over all bursts); each frame's time is its index in the
input (images, videos) or in its burst (cameras): the frames of a burst are equally spaced.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TypeVar

import numpy as np

from service.cli.frames import NO_SCALING, FrameInput, iter_frames
from service.config.model import CameraConfig
from service.errors import SourceError, UsageError
from service.sources.kinds import SourceKind, is_live
from service.sources.redact import redact_url
from service.sources.streams import open_stream

Burst = list[tuple[str, np.ndarray, float]]
"""Consecutive frames ``(name, [H, W, 3] uint8 BGR, time)``."""

T = TypeVar("T")


def each_yields(inputs: Sequence[FrameInput], items: Callable[[FrameInput], Iterator[T]]) -> Iterator[T]:
    """``items(input)`` for every input in turn; ``UsageError`` naming an input that gave nothing (a
    video whose frames cannot be decoded passes the up-front check, then yields no frame)."""
    for item in inputs:
        empty = True
        for value in items(item):
            empty = False
            yield value
        if empty:
            raise UsageError(f"{redact_url(item.source)}: no frame could be read (an empty or broken video?)")


def iter_bursts(
    inputs: Sequence[FrameInput],
    *,
    burst: int,
    every: int,
    count: int,
    interval_s: float,
    prefix_videos: bool = False,
) -> Iterator[Burst]:
    """The bursts of every input in turn (see the module docstring); ``UsageError`` for an input
    that cannot be opened or read (credentials removed from the message)."""
    if not 1 <= burst <= every:
        raise ValueError(f"need 1 <= burst <= every, got burst {burst}, every {every}")
    for item in inputs:
        if item.kind is SourceKind.IMAGES:  # read only the images in bursts
            picked = [k for k in range(len(item.images)) if k % every < burst]
            subset = replace(item, images=tuple(item.images[k] for k in picked))
            yield from _group(zip(picked, iter_frames([subset]), strict=True), burst, every)
            continue
        if not is_live(item.kind):
            yield from _group(enumerate(iter_frames([item], prefix_videos=prefix_videos)), burst, every)
            continue
        prefix = f"{Path(item.source).stem}_" if prefix_videos else ""
        try:
            yield from _camera_bursts(item, burst, count, interval_s, prefix)
        except SourceError as err:
            raise UsageError(f"{redact_url(item.source)}: {err}") from None


def _group(frames: Iterable[tuple[int, tuple[str, np.ndarray]]], burst: int, every: int) -> Iterator[Burst]:
    """``(index, (name, image))`` frames in index order -> the bursts (indices ``k`` with
    ``k % every < burst``, grouped by ``k // every``)."""
    current: Burst = []
    for index, (name, image) in frames:
        if index % every >= burst:
            continue
        if current and index // every != int(current[0][2]) // every:
            yield current
            current = []
        current.append((name, image, float(index)))
    if current:
        yield current


def _camera_bursts(
    item: FrameInput, burst: int, count: int, interval_s: float, prefix: str
) -> Iterator[Burst]:
    """``count`` bursts of a live camera, the first at once."""
    stream = open_stream(CameraConfig(id="input", source=item.source), item.kind, NO_SCALING)
    done, due = 0, 0.0
    current: Burst = []
    try:
        for image, _size, _t in stream.frames():
            if not current and time.monotonic() < due:
                continue
            current.append((f"{prefix}capture_{done * burst + len(current):06d}", image, float(len(current))))
            if len(current) < burst:
                continue
            yield current
            done, current = done + 1, []
            if done >= count:
                return
            due = time.monotonic() + interval_s
    finally:
        stream.close()
    raise SourceError(f"the stream ended after {done} of {count} bursts")
