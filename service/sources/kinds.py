"""What kind of source a camera's ``source`` string names, and the FFmpeg options to open it with."""

from __future__ import annotations

import enum
import glob
import re
from pathlib import Path

from service.config.model import CameraConfig


class SourceKind(enum.StrEnum):
    RTSP = "rtsp"
    HTTP = "http"
    FILE = "file"
    IMAGES = "images"
    V4L2 = "v4l2"


IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"})


def natural_key(path: Path) -> list[int | str]:
    """Sort key for image sequences: ``frame_9`` before ``frame_10`` (numbers compared as numbers)."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def list_images(source: str) -> list[Path]:
    """The image files of a folder, a glob or one file, in ``natural_key`` order."""
    if Path(source).is_dir():
        paths = [p for p in Path(source).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    else:
        paths = [Path(p) for p in glob.glob(source) if Path(p).suffix.lower() in IMAGE_SUFFIXES]
    return sorted(paths, key=natural_key)


def source_kind(source: str) -> SourceKind:
    """``rtsp://...`` -> RTSP, ``https://...`` -> HTTP, ``/dev/video0`` -> V4L2, a folder or glob -> IMAGES."""
    lower = source.lower()
    if lower.startswith(("rtsp://", "rtsps://")):
        return SourceKind.RTSP
    if lower.startswith(("http://", "https://")):
        return SourceKind.HTTP
    if lower.startswith("/dev/video") or lower.startswith("v4l2://"):
        return SourceKind.V4L2
    if glob.has_magic(source) or Path(source).is_dir():
        return SourceKind.IMAGES
    if Path(source).suffix.lower() in IMAGE_SUFFIXES:
        return SourceKind.IMAGES
    return SourceKind.FILE


def is_live(kind: SourceKind) -> bool:
    """Live sources are read as fast as they come; files and image sequences are paced."""
    return kind in (SourceKind.RTSP, SourceKind.HTTP, SourceKind.V4L2)


def is_hls(source: str) -> bool:
    """An HTTP(S) HLS playlist (``.m3u8``): segments come in bursts, frames are paced by their pts."""
    return source.lower().startswith(("http://", "https://")) and source.split("?", 1)[0].lower().endswith(
        ".m3u8"
    )


def ffmpeg_options(camera: CameraConfig, kind: SourceKind) -> dict[str, str]:
    """Container options: transport and socket timeouts (microseconds) so a dead peer cannot hang a read."""
    socket_timeout_us = str(int(max(camera.open_timeout_s, camera.stall_timeout_s) * 1_000_000))
    if kind is SourceKind.RTSP:
        return {
            "rtsp_transport": camera.rtsp_transport,
            "timeout": socket_timeout_us,  # FFmpeg >= 5: socket I/O timeout; older builds call it stimeout
            "fflags": "nobuffer",
            "flags": "low_delay",
            "max_delay": "500000",
            "analyzeduration": "500000",  # find the stream's parameters within 0.5 s, not FFmpeg's 5 s
            "probesize": "500000",
        }
    if kind is SourceKind.HTTP:
        return {
            "timeout": socket_timeout_us,
            "rw_timeout": socket_timeout_us,
            "reconnect": "0",
            "analyzeduration": "1000000",
        }
    if kind is SourceKind.V4L2:
        opts = {}
        if camera.fps:
            opts["framerate"] = str(camera.fps)
        return opts
    return {}
