"""Probe a media file the way a file camera opens it: PyAV opens it, finds a video stream, decodes a frame.

``occupancy config check`` uses it so that a text file renamed ``.mp4`` is not "ok". FFmpeg gives
the same error (``Invalid data found when processing input``) for a file that is no media at all
and for an MP4 cut before its index; its log tells them apart: for content it does not recognise
it guesses the format from the name ("detected only with low score ..., misdetection possible!")
before failing, and for a real MP4 without its ``moov`` box it only says "moov atom not found".
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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


def _explain_invalid(messages: list[str], err: BaseException) -> str:
    """FFmpeg's "invalid data" on open, told apart by what it logged on the way."""
    if any(hint in m for m in messages for hint in LOW_SCORE_HINTS):
        return "not a media file (FFmpeg recognises no format in its content)"
    if any(NO_INDEX_HINT in m for m in messages):
        return f"truncated or missing its index ({NO_INDEX_HINT}): an MP4 cut short or still being written"
    last = next((m.strip() for m in reversed(messages) if m.strip()), "")
    return f"not a readable media file ({last or getattr(err, 'strerror', None) or err})"
