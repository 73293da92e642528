"""The daemon's shared live state: what the pipeline last produced, per camera, and who listens.

The pipeline writes here (``publish_*``); publishers (Zenoh) and the HTTP API read the latest values
and register listeners. ``service.pipeline`` and ``service.api`` both depend on this module and never
on each other.

Listeners are plain callables run on the producer's thread. A listener must return at once and never
block: it hands the item to its own bounded buffer (a deque, an ``asyncio`` queue through
``loop.call_soon_threadsafe``) and drops on overflow. An exception in a listener is contained and
counted (``listener_errors``); it never reaches the pipeline.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np

from service.types import (
    CameraId,
    CameraInfo,
    CameraState,
    CameraStatus,
    CountSnapshot,
    VideoFormat,
    VideoSample,
)

log = logging.getLogger(__name__)

T = TypeVar("T")
Listener = Callable[[T], None]
Unsubscribe = Callable[[], None]


class Topic(Generic[T]):
    """Latest value of one kind plus its listeners; thread-safe."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._lock = threading.Lock()
        self._listeners: tuple[Listener[T], ...] = ()
        self._latest: T | None = None
        self.published = 0
        self.listener_errors = 0

    @property
    def latest(self) -> T | None:
        return self._latest

    @property
    def listener_count(self) -> int:
        return len(self._listeners)

    def subscribe(self, listener: Listener[T], *, replay_latest: bool = False) -> Unsubscribe:
        """Call ``listener`` with every new value (and the current one first if ``replay_latest``)."""
        with self._lock:
            self._listeners = (*self._listeners, listener)
            latest = self._latest
        if replay_latest and latest is not None:
            self._deliver(listener, latest)

        def unsubscribe() -> None:
            with self._lock:
                self._listeners = tuple(x for x in self._listeners if x is not listener)

        return unsubscribe

    def publish(self, value: T) -> None:
        with self._lock:
            self._latest = value
            self.published += 1
            listeners = self._listeners
        for listener in listeners:
            self._deliver(listener, value)

    def _deliver(self, listener: Listener[T], value: T) -> None:
        try:
            listener(value)
        except Exception:
            self.listener_errors += 1
            log.exception("listener of %s failed (contained)", self.name)


@dataclass
class CameraCounters:
    """Monotonic counters per camera, read by ``/metrics`` (written by the pipeline's threads)."""

    frames_in: int = 0
    frames_dropped: int = 0
    frames_encoded: int = 0
    detections_run: int = 0
    reconnects: int = 0
    bad_frames: int = 0


@dataclass
class CameraHub:
    """Everything live about one camera."""

    info: CameraInfo
    counts: Topic[CountSnapshot] = field(init=False)
    status: Topic[CameraStatus] = field(init=False)
    video: Topic[VideoSample] = field(init=False)
    counters: CameraCounters = field(default_factory=CameraCounters)
    video_format: VideoFormat | None = None
    latest_frame: np.ndarray | None = None
    """The latest annotated output frame, ``[H, W, 3]`` uint8 BGR (replaced, never mutated)."""
    latest_frame_index: int = -1
    fps_in: float = 0.0
    """Measured source frame rate (frames per second, smoothed)."""
    detect_hz: float = 0.0
    """Measured detection rate on this camera (passes per second, smoothed)."""

    def __post_init__(self) -> None:
        cam = self.info.id
        self.counts = Topic(f"{cam}/count")
        self.status = Topic(f"{cam}/status")
        self.video = Topic(f"{cam}/video")
        self.status.publish(CameraStatus(cam, CameraState.STARTING, timestamp=0.0))

    @property
    def state(self) -> CameraState:
        latest = self.status.latest
        return latest.state if latest is not None else CameraState.STARTING

    def publish_frame(self, frame: np.ndarray, index: int) -> None:
        """Record the latest annotated frame (the array must not be mutated afterwards)."""
        self.latest_frame, self.latest_frame_index = frame, index


class Hub:
    """All cameras' live state, keyed by camera id, in configuration order."""

    def __init__(self, cameras: list[CameraInfo]) -> None:
        self._cameras: dict[CameraId, CameraHub] = {c.id: CameraHub(c) for c in cameras}
        self.degraded: dict[str, str] = {}
        """Parts that are not working fully, ``{"store": "disk full: ..."}``; empty when healthy."""

    def __contains__(self, camera: object) -> bool:
        return camera in self._cameras

    def get(self, camera: CameraId) -> CameraHub | None:
        return self._cameras.get(camera)

    def cameras(self) -> list[CameraHub]:
        return list(self._cameras.values())

    def ids(self) -> list[CameraId]:
        return list(self._cameras)
