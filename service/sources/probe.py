"""Probe a camera's source the way the daemon opens it, to learn that it plays and its frame size.

A media file: PyAV opens it, finds a video stream, decodes a frame (:func:`probe_media`). An image
folder or glob: the first image in the order ``ImageStream`` plays them (:func:`probe_images`). A live
stream (RTSP, HTTP MJPEG/HLS): ``AvStream`` with the camera's own FFmpeg options, one decoded frame
within a deadline (:func:`probe_live`).

``occupancy config check`` uses them so that a text file renamed ``.mp4`` is not "ok". FFmpeg gives
the same error (``Invalid data found when processing input``) for a file that is no media at all
and for an MP4 cut before its index; its log tells them apart: for content it does not recognise
it guesses the format from the name ("detected only with low score ..., misdetection possible!")
before failing, and for a real MP4 without its ``moov`` box it only says "moov atom not found".
"""

from __future__ import annotations

import glob
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from service.config.model import CameraConfig
    from service.sources.kinds import SourceKind

LOW_SCORE_HINTS = ("misdetection possible", "detected only with low score")
"""FFmpeg's warning when it picked the demuxer from the file name, not the content."""
NO_INDEX_HINT = "moov atom not found"


@dataclass(frozen=True)
class MediaProbe:
    """What probing a media file found: ``problem`` (one line; None when a frame decoded) and the
    first decoded frame's ``width`` x ``height`` in pixels (0 when none decoded)."""

    problem: str | None
    width: int = 0
    height: int = 0


def probe_media_file(path: str | Path) -> str | None:
    """None when ``path`` opens, has a video stream and decodes one frame; else the problem, one line.

    ``FileNotFoundError`` when ``path`` does not exist (the caller decides whether that matters).
    """
    return probe_media(path).problem


def probe_media(path: str | Path) -> MediaProbe:
    """:func:`probe_media_file` with the first frame's size (a file camera's original frame size)."""
    import av
    import av.logging

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(str(path))
    if path.is_dir():
        return MediaProbe("is a folder, not a media file")
    if path.stat().st_size == 0:
        return MediaProbe("an empty file, not a media file")
    previous, skip = av.logging.get_level(), av.logging.get_skip_repeated()
    av.logging.set_level(av.logging.WARNING)  # FFmpeg's messages reach Python only at a set level
    av.logging.set_skip_repeated(False)  # the same message for the previous file must count again
    try:
        with av.logging.Capture() as logs:
            try:
                container = av.open(str(path))
            except av.error.InvalidDataError as err:
                return MediaProbe(_explain_invalid([str(message) for _, _, message in logs], err))
            except (av.error.FFmpegError, OSError) as err:
                return MediaProbe(f"cannot open: {getattr(err, 'strerror', None) or err}")
    finally:
        av.logging.set_level(previous)
        av.logging.set_skip_repeated(skip)
    with container:
        if not container.streams.video:
            kinds = sorted({str(s.type) for s in container.streams})
            return MediaProbe(f"no video stream (streams: {', '.join(kinds) or 'none'})")
        try:
            for frame in container.decode(video=0):
                return MediaProbe(None, int(frame.width), int(frame.height))
        except (av.error.FFmpegError, OSError) as err:
            return MediaProbe(f"damaged: no video frame decodes ({getattr(err, 'strerror', None) or err})")
    return MediaProbe("no video frame decodes (the video stream is empty or cut short)")


def probe_images(source: str) -> MediaProbe:
    """The size of the first image of an image-sequence source (a folder, a glob or one image file),
    taken in the order the daemon plays them (``list_images``) and read as it reads them (OpenCV).

    A problem for an empty folder, a glob that matches no image, or a first image that does not
    read. ``FileNotFoundError`` when the folder (a glob's folder, the one image file) is not here.
    """
    import cv2

    from service.sources.kinds import IMAGE_SUFFIXES, list_images

    if not _image_source_base(source).exists():
        raise FileNotFoundError(source)
    paths = list_images(source)
    if not paths:
        if Path(source).is_dir():
            return MediaProbe(f"an empty folder: no image files ({', '.join(sorted(IMAGE_SUFFIXES))})")
        return MediaProbe("no image files match")
    first = paths[0]
    image = cv2.imread(str(first), cv2.IMREAD_COLOR)
    if image is None or image.ndim != 3 or min(image.shape[:2]) < 2:
        return MediaProbe(f"the first image {first.name} is not a readable image")
    height, width = image.shape[:2]
    return MediaProbe(None, int(width), int(height))


def _image_source_base(source: str) -> Path:
    """The part of an image source that must exist here: a glob's leading folder, else the path."""
    if not glob.has_magic(source):
        return Path(source)
    parts = Path(source).parts
    first_magic = next(i for i, part in enumerate(parts) if glob.has_magic(part))
    return Path(*parts[:first_magic]) if first_magic else Path(".")


def probe_live(camera: CameraConfig, kind: SourceKind, timeout_s: float) -> MediaProbe:
    """Open a live source (RTSP/RTSPS, HTTP MJPEG or HLS) as the daemon does (``AvStream``: the
    camera's FFmpeg options, its RTSP transport) and decode one frame, giving up after ``timeout_s``.

    The problem (credentials removed) when it cannot be opened or no frame decodes in time.
    """
    from service.sources.redact import redact_text, url_secrets

    bounded = camera.model_copy(update={"open_timeout_s": timeout_s, "stall_timeout_s": timeout_s})
    found: list[MediaProbe] = []
    worker = threading.Thread(
        target=lambda: found.append(_first_live_frame(bounded, kind)), name="probe-live", daemon=True
    )
    worker.start()
    worker.join(timeout_s)  # the stream's own timeouts end the thread soon after, at the latest
    if not found:
        return MediaProbe(f"no frame within {timeout_s:g} s")
    problem = found[0].problem
    if problem is not None:
        return MediaProbe(redact_text(problem, url_secrets(camera.source)))
    return found[0]


def _first_live_frame(camera: CameraConfig, kind: SourceKind) -> MediaProbe:
    from service.errors import SourceError
    from service.sources.streams import AvStream

    try:
        stream = AvStream(camera, kind, work_side=64)  # a small conversion: only the size counts
    except SourceError as err:
        return MediaProbe(str(err))
    try:
        for _image, (width, height), _time in stream.frames():
            return MediaProbe(None, int(width), int(height))
    except SourceError as err:
        return MediaProbe(str(err))
    except Exception as err:  # anything else PyAV raises on a strange stream: a problem, not a crash
        return MediaProbe(f"read failed: {err}")
    finally:
        stream.close()
    return MediaProbe("the stream ended before a video frame decoded")


def _explain_invalid(messages: list[str], err: BaseException) -> str:
    """FFmpeg's "invalid data" on open, told apart by what it logged on the way."""
    if any(hint in m for m in messages for hint in LOW_SCORE_HINTS):
        return "not a media file (FFmpeg recognises no format in its content)"
    if any(NO_INDEX_HINT in m for m in messages):
        return f"truncated or missing its index ({NO_INDEX_HINT}): an MP4 cut short or still being written"
    last = next((m.strip() for m in reversed(messages) if m.strip()), "")
    return f"not a readable media file ({last or getattr(err, 'strerror', None) or err})"
