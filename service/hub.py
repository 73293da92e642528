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
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np

from service.types import (
    AdaptationStatus,
    CameraId,
    CameraInfo,
    CameraState,
    CameraStatus,
    CountingStatus,
    CountSnapshot,
    MqttStats,
    VideoFormat,
    VideoSample,
    ZenohLink,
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


RATE_WINDOW_S = 5.0
"""Seconds over which ``fps_in`` and ``detect_hz`` count events."""


class RateMeter:
    """Events per second over a sliding window of ``window_s`` seconds; thread-safe.

    ``tick(now)`` records an event at ``now`` (``time.monotonic()`` seconds); ``rate(now)`` counts
    the events in ``(now - window_s, now]`` and divides by ``window_s`` once the meter has run that
    long (before that: the events after the first one over the time since it). So one late frame
    followed by an early one moves the rate by at most one event per window, where an average of
    ``1 / gap`` jumps (a 5 ms gap after a late frame reads as 200 fps); when events stop, the rate
    falls to 0 within ``window_s``.
    """

    def __init__(self, window_s: float = RATE_WINDOW_S, max_events: int = 10_000) -> None:
        if window_s <= 0:
            raise ValueError("window_s must be positive")
        self.window_s = window_s
        self._times: deque[float] = deque(maxlen=max_events)
        self._first: float | None = None
        self._lock = threading.Lock()
        self.events = 0
        """Events recorded since the start (never reset)."""

    def tick(self, now: float | None = None) -> None:
        """Record one event at ``now`` (default ``time.monotonic()``)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            if self._first is None:
                self._first = now
            self._times.append(now)
            self.events += 1
            self._expire(now)

    def rate(self, now: float | None = None) -> float:
        """Events per second at ``now`` (default ``time.monotonic()``); 0.0 before two events."""
        now = time.monotonic() if now is None else now
        with self._lock:
            self._expire(now)
            if self._first is None or not self._times:
                return 0.0
            if now - self._first >= self.window_s:
                return len(self._times) / self.window_s
            if len(self._times) < 2 or self._times[-1] <= self._first:
                return 0.0
            return (len(self._times) - 1) / (self._times[-1] - self._first)

    def _expire(self, now: float) -> None:
        times, start = self._times, now - self.window_s
        while times and times[0] <= start:
            times.popleft()


@dataclass
class CameraCounters:
    """Monotonic counters per camera, read by ``/metrics`` (written by the pipeline's threads)."""

    frames_in: int = 0
    frames_dropped: int = 0
    frames_encoded: int = 0
    detections_run: int = 0
    detections_carried: int = 0
    """Counts carried instead of detected: the frame had not changed (``model.max_carry_s``)."""
    reconnects: int = 0
    bad_frames: int = 0


@dataclass
class CameraHub:
    """Everything live about one camera."""

    info: CameraInfo
    counts: Topic[CountSnapshot] = field(init=False)
    status: Topic[CameraStatus] = field(init=False)
    video: Topic[VideoSample] = field(init=False)
    counting: Topic[CountingStatus] = field(init=False)
    """Which detector counts the camera and why (``service.counting``), published when it changes."""
    counters: CameraCounters = field(default_factory=CameraCounters)
    video_format: VideoFormat | None = None
    latest_frame: np.ndarray | None = None
    """The latest annotated output frame, ``[H, W, 3]`` uint8 BGR (replaced, never mutated)."""
    latest_frame_index: int = -1
    frame_rate: RateMeter = field(default_factory=RateMeter)
    """Source frames handed on (the reader ticks it once per frame)."""
    detect_rate: RateMeter = field(default_factory=RateMeter)
    """Detection passes on this camera (the detection worker ticks it once per pass)."""
    adaptation: AdaptationStatus | None = None
    """The camera's background site adaptation (None when ``adaptation.enabled`` is off); replaced, never mutated."""

    def __post_init__(self) -> None:
        cam = self.info.id
        self.counts = Topic(f"{cam}/count")
        self.status = Topic(f"{cam}/status")
        self.video = Topic(f"{cam}/video")
        self.counting = Topic(f"{cam}/counting")
        self.status.publish(CameraStatus(cam, CameraState.STARTING, timestamp=0.0))

    @property
    def fps_in(self) -> float:
        """Source frames per second over the last ``RATE_WINDOW_S`` seconds (see :class:`RateMeter`)."""
        return self.frame_rate.rate()

    @property
    def detect_hz(self) -> float:
        """Detection passes per second on this camera over the last ``RATE_WINDOW_S`` seconds."""
        return self.detect_rate.rate()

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
        self.outputs: dict[str, str] = {}
        """Optional outputs and their state for ``/health``: ``{"rtsp": "rtsp://host:8554/{camera}"}``,
        ``{"rtsp": "off: rtsp.enabled is false"}``."""
        self.zenoh_link: ZenohLink | None = None
        """The Zenoh publisher's link (set by it; None while Zenoh is off or not started)."""
        self.mqtt_stats: Callable[[], MqttStats] | None = None
        """The MQTT publisher's link and counters, read at scrape time (set by it; None while MQTT is off)."""

    def __contains__(self, camera: object) -> bool:
        return camera in self._cameras

    def get(self, camera: CameraId) -> CameraHub | None:
        return self._cameras.get(camera)

    def cameras(self) -> list[CameraHub]:
        return list(self._cameras.values())

    def ids(self) -> list[CameraId]:
        return list(self._cameras)
