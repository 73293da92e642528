"""Camera sources: PyAV readers (RTSP/RTSPS, HTTP MJPEG/HLS, files, V4L2) and image sequences.

One ``SourceReader`` thread per camera decodes frames and puts only the latest into a ``LatestFrame``
mailbox; it reconnects with ``clients.backoff.Backoff`` and publishes the camera's state on the hub.
"""

from service.sources.frame import Frame, LatestFrame
from service.sources.kinds import SourceKind, source_kind
from service.sources.reader import SourceReader
from service.sources.redact import redact_url
from service.sources.watchdog import StallWatchdog

__all__ = [
    "Frame",
    "LatestFrame",
    "SourceKind",
    "SourceReader",
    "StallWatchdog",
    "redact_url",
    "source_kind",
]
