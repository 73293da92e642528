"""Per-camera output thread: annotate every frame with the latest detections, encode, publish on the hub."""

from __future__ import annotations

import logging

import numpy as np

from service.config.model import VideoConfig
from service.pipeline.annotate import Placement, compose, draw, fit
from service.pipeline.annotate_tracks import draw_tracks
from service.pipeline.detect import CameraSlot
from service.pipeline.encode import PTS_HZ, H264Encoder, output_size
from service.sources.frame import Frame
from service.sources.priority import FRAME_PATH_NICE, lower_current_thread
from service.worker import Worker

log = logging.getLogger(__name__)

DEFAULT_FPS = 15.0
"""Frame rate announced for a source whose rate is not known yet (the pts carry the real timing)."""


_NO_BOXES = np.zeros((0, 5), dtype=np.float32)
_NO_MASK = np.zeros(0, dtype=bool)


class RateCap:
    """``video.fps``: admits frames on a fixed grid of ``1 / fps`` seconds, not by the last gap.

    ``admit(arrival)`` is True for a frame that arrives no earlier than a quarter period before the
    next slot of the grid; each admitted frame moves the slot one period on. A late frame does not
    shift the grid, so the frame after it (which comes early relative to the late one) still gets
    its slot: a source at the cap's own rate keeps every frame whatever its jitter, where comparing
    each gap with the period dropped a frame after every late one. A source that fell more than
    one period behind the grid restarts it. ``skipped`` counts the frames refused.
    """

    def __init__(self, fps: float | None) -> None:
        self.period = 1.0 / fps if fps else 0.0
        self._next: float | None = None
        self.skipped = 0

    def admit(self, arrival: float) -> bool:
        """Whether to encode a frame that arrived at ``arrival`` (monotonic seconds)."""
        if not self.period:
            return True
        if self._next is not None and arrival < self._next - 0.25 * self.period:
            self.skipped += 1
            return False
        if self._next is None or arrival > self._next + self.period:
            self._next = arrival  # first frame, or far behind the grid: restart it here
        self._next += self.period
        return True


class CameraOutput(Worker):
    """Takes each new frame from the camera's mailbox (the newest when it falls behind), draws the
    latest ``Overlay`` on a copy scaled to ``video.max_side``, encodes it with the camera's one
    ``H264Encoder`` and publishes: ``cam.video_format`` (before the first sample), ``cam.video``
    samples, ``cam.publish_frame`` (snapshots), ``counters.frames_encoded``.

    The output size is fixed by the first frame; a later change of the source's resolution is
    letterboxed into it, so no consumer has to restart its decoder. ``video.fps`` caps the rate
    (:class:`RateCap`). The frame says ``NAME  N people`` with ``N`` the smoothed count rounded
    (``Overlay.people``, the number the web pages show big) and ``raw M`` (the boxes drawn).
    """

    def __init__(self, slot: CameraSlot, video: VideoConfig, *, nice: int = FRAME_PATH_NICE) -> None:
        self.slot, self.video, self.nice = slot, video, nice
        super().__init__(f"output-{slot.config.id}")
        self.encoder: H264Encoder | None = None
        self._placement: Placement | None = None
        self._placed_for: tuple[int, int] = (0, 0)
        self._t0: float | None = None
        self.errors = 0
        self.cap = RateCap(video.fps)
        """The ``video.fps`` cap (``cap.skipped``: frames it left out)."""

    def _run(self) -> None:
        lower_current_thread(self.nice)  # counts first: the detector gets the CPU when it is short
        cap = self.cap
        mailbox = self.slot.mailbox
        while not self._stop.is_set():
            frame = mailbox.take(timeout=0.25)
            if frame is None:
                if mailbox.closed:
                    break
                continue
            if not cap.admit(frame.arrival):
                continue
            try:
                self._emit(frame)
            except Exception:
                self.errors += 1
                log.exception(
                    "camera %s: annotating/encoding a frame failed (contained)", self.slot.config.id
                )
                if self.errors > 100:
                    self._stop.wait(1.0)
        if self.encoder is not None:
            self.encoder.close()

    def _emit(self, frame: Frame) -> None:
        cam = self.slot.cam
        if self.encoder is None:
            width, height = output_size(*frame.original_size, self.video.max_side)
            nominal = frame.source_fps if 1 <= frame.source_fps <= 240 else 0.0
            fps = self.slot.config.fps or nominal or (cam.fps_in if cam.fps_in > 1 else DEFAULT_FPS)
            if self.video.fps:
                fps = min(fps, self.video.fps)
            self.encoder = H264Encoder(self.slot.config.id, width, height, round(fps, 3), self.video)
            self._t0 = frame.arrival
        encoder = self.encoder
        if self._placement is None or self._placed_for != frame.original_size:
            self._placement = fit(frame.original_size, (encoder.width, encoder.height))
            self._placed_for = frame.original_size
        out = compose(frame.image, self._placement, frame.original_size)
        overlay = self.slot.overlay
        # The headline is the smoothed count, rounded, as on the web pages; the raw count of the
        # pass whose boxes are drawn goes beside the time.
        boxes, counted, people, raw = (
            (overlay.boxes, overlay.counted, overlay.people, overlay.count)
            if overlay is not None
            else (_NO_BOXES, _NO_MASK, None, None)
        )
        draw(
            out,
            self._placement,
            boxes,
            counted,
            people,
            self.slot.config.name,
            self.slot.config.roi,
            frame.timestamp,
            raw=raw,
        )
        draw_tracks(out, self._placement, overlay, self.slot.config)
        assert self._t0 is not None
        pts = round((frame.arrival - self._t0) * PTS_HZ)
        samples = encoder.encode(out, pts)
        if samples and cam.video_format is None:
            cam.video_format = encoder.video_format
        cam.publish_frame(out, frame.index)
        for sample in samples:
            cam.video.publish(sample)
        cam.counters.frames_encoded += 1
