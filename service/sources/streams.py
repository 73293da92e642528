"""Decoded frame iterators over PyAV containers and image sequences, one per source kind.

Each stream yields ``(image, original_size, media_time_s)``: ``image`` is ``[H, W, 3]`` uint8 BGR
scaled down so its longest side is at most ``work_side``; ``original_size`` is the source's
``(width, height)``; ``media_time_s`` is the frame's presentation time in seconds (None when the
source has none). Errors are raised as ``SourceError`` with credentials already removed.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from service.config.model import CameraConfig
from service.errors import SourceError
from service.sources.kinds import SourceKind, ffmpeg_options, is_hls, list_images
from service.sources.redact import redact_text, url_secrets

log = logging.getLogger(__name__)


INTRA_ONLY_CODECS = frozenset({"mjpeg", "rawvideo", "png", "bmp", "jpeg2000", "jpegls"})
"""Codecs whose every frame decodes alone (no waiting for a keyframe after damage)."""


class StallError(SourceError):
    """The source is open but no (decodable) frame came for ``stall_timeout_s``."""


DecodedItem = tuple[np.ndarray, tuple[int, int], float | None]


class FrameStream(Protocol):
    """An open source: iterate for frames, close when done.

    ``bad_frames`` counts frames skipped as undecodable; ``fps`` is the nominal rate (0: unknown).
    """

    bad_frames: int
    fps: float

    def frames(self) -> Iterator[DecodedItem]: ...

    def close(self) -> None: ...


def work_dims(width: int, height: int, work_side: int) -> tuple[int, int]:
    """Size scaled down (never up) so the longest side is at most ``work_side``."""
    longest = max(width, height)
    if longest <= work_side:
        return width, height
    scale = work_side / longest
    return max(2, round(width * scale / 2) * 2), max(2, round(height * scale / 2) * 2)


class AvStream:
    """A PyAV container (RTSP, HTTP, file, V4L2) decoded to BGR frames.

    Opening and every read give up after the camera's timeouts (``open_timeout_s``,
    ``stall_timeout_s``), so a peer that accepts and never answers cannot hang the reader.
    Frames before the first keyframe and frames the decoder marks corrupt are skipped and counted in
    ``bad_frames``; a packet the decoder refuses is skipped too. ``SourceError`` when nothing
    decodable arrives for ``stall_timeout_s``.
    """

    def __init__(self, camera: CameraConfig, kind: SourceKind, work_side: int) -> None:
        import av

        self._av = av
        self.camera, self.kind, self.work_side = camera, kind, work_side
        self.bad_frames = 0
        self._secrets = url_secrets(camera.source)
        url = camera.source
        fmt = None
        if kind is SourceKind.V4L2:
            url, fmt = url.removeprefix("v4l2://"), "v4l2"
        no_answer = f"cannot open: no answer within {camera.open_timeout_s:g} s"
        started = time.monotonic()
        try:
            self._container = av.open(
                url,
                format=fmt,
                options=ffmpeg_options(camera, kind),
                # PyAV's read timeout fires after about twice its value on RTSP: halve it.
                timeout=(camera.open_timeout_s, camera.stall_timeout_s / 2),
            )
        except av.error.ExitError:
            raise SourceError(no_answer) from None
        except (av.error.FFmpegError, OSError) as err:
            if time.monotonic() - started >= camera.open_timeout_s:
                # the open timed out: FFmpeg's RTSP demuxer reports its interrupted handshake as
                # "Invalid data found when processing input"
                raise SourceError(no_answer) from None
            raise SourceError(self._explain("cannot open", err)) from None
        try:
            self._stream = self._container.streams.video[0]
        except IndexError:
            self._container.close()
            raise SourceError("no video stream") from None
        self._stream.thread_type = "AUTO" if kind is SourceKind.FILE else "SLICE"
        rate = self._stream.average_rate or self._stream.guessed_rate
        self.fps = float(rate) if rate else 0.0
        self.min_gap_s = 1.0 / camera.fps if camera.fps else 0.0
        """``camera.fps`` cap: frames closer than this are dropped before colour conversion."""
        self.intra_only = self._stream.codec_context.name in INTRA_ONLY_CODECS

    def _explain(self, what: str, err: BaseException) -> str:
        text = getattr(err, "strerror", None) or str(err)
        return redact_text(f"{what}: {text}", self._secrets)

    def frames(self) -> Iterator[DecodedItem]:
        av = self._av
        seen_key = self.intra_only  # MJPEG/raw: every frame stands alone
        last_good = time.monotonic()
        last_taken: float | None = None
        stall = self.camera.stall_timeout_s
        paced_by_media = self.kind is SourceKind.FILE or is_hls(self.camera.source)
        packets = self._container.demux(self._stream)
        while True:
            try:
                packet = next(packets)
            except StopIteration:
                return
            except av.error.EOFError:
                return
            except (av.error.FFmpegError, OSError) as err:
                if isinstance(err, av.error.ExitError):
                    raise StallError(f"no data for {stall:g} s (read timed out)") from None
                raise SourceError(self._explain("read failed", err)) from None
            try:
                decoded = packet.decode()
            except av.error.FFmpegError:
                self.bad_frames += 1
                seen_key = self.intra_only
                decoded = []
            for frame in decoded:
                if frame.key_frame:
                    seen_key = True
                if frame.is_corrupt:  # and every frame predicted from it, up to the next keyframe
                    seen_key = self.intra_only
                if not seen_key or frame.is_corrupt:
                    self.bad_frames += 1
                    continue
                width, height = frame.width, frame.height
                if width < 2 or height < 2:
                    self.bad_frames += 1
                    continue
                last_good = time.monotonic()
                if self.min_gap_s:
                    t = frame.time if paced_by_media and frame.time is not None else last_good
                    if last_taken is not None and 0 <= t - last_taken < self.min_gap_s * 0.95:
                        continue  # over the fps cap: skipped before the costly conversion
                    last_taken = t
                ww, hh = work_dims(width, height, self.work_side)
                image = frame.to_ndarray(format="bgr24", width=ww, height=hh)
                yield image, (width, height), frame.time
                last_good = time.monotonic()  # the consumer's time with the frame is not a stall
            if time.monotonic() - last_good > stall:
                raise StallError(f"no decodable frame for {stall:g} s")

    def close(self) -> None:
        try:
            self._container.close()
        except Exception:  # closing a broken container must not mask the original error
            log.debug("close failed", exc_info=True)


class ImageStream:
    """Image files (a folder, a glob, or one file) played in name order as a sequence."""

    def __init__(self, camera: CameraConfig, work_side: int, default_fps: float = 10.0) -> None:
        self.camera, self.work_side = camera, work_side
        self.fps = camera.fps or default_fps
        self.bad_frames = 0  # image sequences play at camera.fps (default 10 per second)
        source = camera.source
        paths = list_images(source)
        if not paths:
            raise SourceError(f"no image files match {source}")
        self.paths = paths

    def frames(self) -> Iterator[DecodedItem]:
        for i, path in enumerate(self.paths):
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None or image.ndim != 3 or min(image.shape[:2]) < 2:
                self.bad_frames += 1
                log.warning("%s: not a readable image, skipped", path.name)
                continue
            height, width = image.shape[:2]
            ww, hh = work_dims(width, height, self.work_side)
            if (ww, hh) != (width, height):
                image = cv2.resize(image, (ww, hh), interpolation=cv2.INTER_AREA)
            yield image, (width, height), i / self.fps

    def close(self) -> None:
        pass


def open_stream(camera: CameraConfig, kind: SourceKind, work_side: int) -> FrameStream:
    """Open ``camera.source`` as ``kind``; raises ``SourceError`` (credentials removed)."""
    if kind is SourceKind.IMAGES:
        return ImageStream(camera, work_side)
    if kind is SourceKind.FILE and not Path(camera.source).exists():
        raise SourceError(f"no such file: {camera.source}")
    return AvStream(camera, kind, work_side)
