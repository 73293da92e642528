"""Per-camera output thread: annotate every frame with the latest detections, encode, publish on the hub."""

from __future__ import annotations

import logging
import threading

import numpy as np

from service.config.model import VideoConfig
from service.pipeline.annotate import Placement, compose, draw, fit
from service.pipeline.detect import CameraSlot
from service.pipeline.encode import PTS_HZ, H264Encoder, output_size
from service.sources.frame import Frame
from service.sources.priority import FRAME_PATH_NICE, lower_current_thread

log = logging.getLogger(__name__)

DEFAULT_FPS = 15.0
"""Frame rate announced for a source whose rate is not known yet (the pts carry the real timing)."""


_NO_BOXES = np.zeros((0, 5), dtype=np.float32)
_NO_MASK = np.zeros(0, dtype=bool)


class CameraOutput:
    """Takes each new frame from the camera's mailbox (the newest when it falls behind), draws the
    latest ``Overlay`` on a copy scaled to ``video.max_side``, encodes it with the camera's one
    ``H264Encoder`` and publishes: ``cam.video_format`` (before the first sample), ``cam.video``
    samples, ``cam.publish_frame`` (snapshots), ``counters.frames_encoded``.

    The output size is fixed by the first frame; a later change of the source's resolution is
    letterboxed into it, so no consumer has to restart its decoder. ``video.fps`` caps the rate.
    """

    def __init__(self, slot: CameraSlot, video: VideoConfig, *, nice: int = FRAME_PATH_NICE) -> None:
        self.slot, self.video, self.nice = slot, video, nice
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"output-{slot.config.id}", daemon=True)
        self.encoder: H264Encoder | None = None
        self._placement: Placement | None = None
        self._placed_for: tuple[int, int] = (0, 0)
        self._t0: float | None = None
        self.errors = 0

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _run(self) -> None:
        lower_current_thread(self.nice)  # counts first: the detector gets the CPU when it is short
        min_gap = 1.0 / self.video.fps if self.video.fps else 0.0
        last = -1e9
        mailbox = self.slot.mailbox
        while not self._stop.is_set():
            frame = mailbox.take(timeout=0.25)
            if frame is None:
                if mailbox.closed:
                    break
                continue
            if min_gap and frame.arrival - last < min_gap * 0.95:
                continue
            last = frame.arrival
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
        boxes, counted, count = (
            (overlay.boxes, overlay.counted, overlay.count)
            if overlay is not None
            else (_NO_BOXES, _NO_MASK, None)
        )
        draw(
            out,
            self._placement,
            boxes,
            counted,
            count,
            self.slot.config.name,
            self.slot.config.roi,
            frame.timestamp,
        )
        assert self._t0 is not None
        pts = round((frame.arrival - self._t0) * PTS_HZ)
        samples = encoder.encode(out, pts)
        if samples and cam.video_format is None:
            cam.video_format = encoder.video_format
        cam.publish_frame(out, frame.index)
        for sample in samples:
            cam.video.publish(sample)
        cam.counters.frames_encoded += 1
