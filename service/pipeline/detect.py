"""The detection worker: one thread for every camera, batching the newest frames into one forward pass."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from service.config.model import CameraConfig
from service.hub import CameraHub
from service.pipeline.count import MedianSmoother, inside_roi
from service.pipeline.track import CameraTracking, TrackStep
from service.sources.frame import Frame, LatestFrame
from service.types import CountSnapshot, Detection, LineFigure, ZoneFigure, people_count

log = logging.getLogger(__name__)


class BatchDetector(Protocol):
    """What the pipeline needs of ``models.Detector``.

    ``detect_batch(frames)`` takes ``[H, W, 3]`` uint8 BGR frames (sizes may differ) and returns one
    result per frame with ``.boxes`` ``[N, 5]`` ``[cx, cy, w, h, deg]`` in that frame's pixels and
    ``.scores`` ``[N]``, after ONMS at the detector's counting threshold.
    """

    def detect_batch(self, frames: list[np.ndarray]) -> Sequence[Any]: ...


@dataclass(frozen=True, slots=True)
class Overlay:
    """The latest detections of one camera, as the annotator draws them (original pixels)."""

    boxes: np.ndarray  # [N, 5] float32
    counted: np.ndarray  # [N] bool, inside the region of interest
    count: int
    """Raw count of this pass: the boxes inside the region of interest."""
    frame: int
    smoothed: float | None = None
    """The smoothed count of the same pass (``CountSnapshot.smoothed``); None: the raw count."""
    track_ids: np.ndarray | None = None
    """``[N]`` int64 track id of each box (0: none yet); None when tracking is off."""
    trails: tuple[tuple[int, tuple[tuple[float, float], ...]], ...] = ()
    """``(track id, recent centres in original pixels)`` of the tracks seen in this pass."""
    track: TrackStep | None = None
    """The pass's zone states and line totals (None when tracking is off)."""

    @property
    def people(self) -> int:
        """The headline number drawn on the video: the smoothed count rounded (``people_count``)."""
        return people_count(self.count if self.smoothed is None else self.smoothed)


@dataclass
class CameraSlot:
    """Per-camera state the detection worker and the output thread share."""

    config: CameraConfig
    cam: CameraHub
    mailbox: LatestFrame
    smoother: MedianSmoother
    min_interval_s: float = 0.0
    detector_key: str = ""
    """Which detector runs this camera: ``""`` the daemon's, else the camera's own weights file."""
    last_index: int = -1
    next_due: float = 0.0
    overlay: Overlay | None = field(default=None)
    tracking: CameraTracking | None = None
    """Built at the first pass (it needs the frame size) when ``config.tracking.enabled``."""
    line_totals: dict[str, tuple[int, int]] = field(default_factory=dict)
    """Stored ``{line: (in, out)}`` totals the camera's lines start from (a restart keeps them)."""


SnapshotSink = Callable[[CountSnapshot], None]


class DetectWorker:
    """Runs the detector as often as it can (or at ``detect_hz`` per camera) on each camera's newest frame.

    When several cameras have a new frame waiting, the ones that share a detector go through one
    ``detect_batch`` call (at most ``max_batch`` frames). ``detectors`` maps a slot's
    ``detector_key`` to its detector (``""``: ``detector``); ``swap(key, detector)`` replaces one
    between two passes, so new weights take over without a restart and without a gap in the video. Each result is scaled to original pixels, counted inside the camera's
    region of interest, smoothed, and published as a ``CountSnapshot`` on ``cam.counts``; ``sinks``
    (the history store) get it too. A detector error is logged and counted, never fatal.
    """

    def __init__(
        self,
        detector: BatchDetector,
        slots: list[CameraSlot],
        *,
        sinks: Sequence[SnapshotSink] = (),
        max_batch: int = 8,
        wake: threading.Event | None = None,
        detectors: dict[str, BatchDetector] | None = None,
    ) -> None:
        self.detectors: dict[str, BatchDetector] = {"": detector, **(detectors or {})}
        self.slots, self.sinks = slots, tuple(sinks)
        missing = {slot.detector_key for slot in slots} - set(self.detectors)
        if missing:
            raise KeyError(f"no detector for {sorted(missing)}")
        self.swaps = 0
        self.max_batch = max_batch
        self.wake = wake or threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="detect", daemon=True)
        self.passes = 0
        self.errors = 0
        self.batch_sizes: list[int] = []

    @property
    def detector(self) -> BatchDetector:
        """The daemon-wide detector (key ``""``)."""
        return self.detectors[""]

    def swap(self, key: str, detector: BatchDetector) -> None:
        """Use ``detector`` for the cameras of ``key`` from the next pass on (the current one finishes)."""
        if key not in self.detectors:
            raise KeyError(key)
        self.detectors = {**self.detectors, key: detector}  # one reference swap: no lock needed
        self.swaps += 1

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.wake.set()

    def join(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _ready(self, now: float) -> tuple[list[tuple[CameraSlot, Frame]], float]:
        """Slots with a new frame due now, and how long until the next one is due (if none is)."""
        ready: list[tuple[CameraSlot, Frame]] = []
        wait = 0.5
        for slot in self.slots:
            frame = slot.mailbox.peek()
            if frame is None or frame.index <= slot.last_index:
                continue
            if now < slot.next_due:
                wait = min(wait, slot.next_due - now)
                continue
            ready.append((slot, frame))
        ready.sort(key=lambda item: item[1].arrival)
        return ready[: self.max_batch], wait

    def _run(self) -> None:
        while not self._stop.is_set():
            self.wake.clear()
            ready, wait = self._ready(time.monotonic())
            if not ready:
                self.wake.wait(wait)
                continue
            detectors = self.detectors
            groups: dict[str, list[tuple[CameraSlot, Frame]]] = {}
            for item in ready:
                groups.setdefault(item[0].detector_key, []).append(item)
            for key, group in groups.items():
                try:
                    results = detectors[key].detect_batch([frame.image for _, frame in group])
                except Exception:
                    self.errors += 1
                    log.exception("detector failed on a batch of %d (contained; retrying in 1 s)", len(group))
                    self._stop.wait(1.0)
                    continue
                self.passes += 1
                self.batch_sizes = [*self.batch_sizes[-999:], len(group)]
                for (slot, frame), result in zip(group, results, strict=True):
                    try:
                        self._publish(slot, frame, result)
                    except Exception:
                        self.errors += 1
                        log.exception("camera %s: publishing a count failed (contained)", slot.config.id)

    @staticmethod
    def _zones(step: TrackStep | None) -> tuple[ZoneFigure, ...]:
        if step is None:
            return ()
        return tuple(
            ZoneFigure(z.zone, z.count, z.mean_dwell_s, z.max_dwell_s, z.track_ids) for z in step.zones
        )

    @staticmethod
    def _lines(step: TrackStep | None) -> tuple[LineFigure, ...]:
        if step is None:
            return ()
        return tuple(
            LineFigure(
                line, n_in, n_out, tuple((c.track_id, c.direction) for c in step.crossings if c.line == line)
            )
            for line, (n_in, n_out) in step.totals.items()
        )

    @staticmethod
    def _track(slot: CameraSlot, frame: Frame, boxes: np.ndarray, scores: np.ndarray) -> TrackStep | None:
        """Run the pass through the camera's tracker, lines and zones (None when tracking is off)."""
        if not slot.config.tracking.enabled:
            return None
        if slot.tracking is None:
            width, height = frame.original_size
            if not width or not height:
                height, width = (round(v * frame.scale) for v in frame.image.shape[:2])
            slot.tracking = CameraTracking.from_config(slot.config, width, height)
            slot.tracking.restore_totals(slot.line_totals)
        return slot.tracking.step(boxes, scores, frame.timestamp)

    def _publish(self, slot: CameraSlot, frame: Frame, result: Any) -> None:
        boxes = np.array(result.boxes, dtype=np.float32).reshape(-1, 5)
        scores = np.asarray(result.scores, dtype=np.float32).reshape(-1)
        if frame.scale != 1.0:
            boxes[:, :4] *= frame.scale  # working pixels -> original pixels
        counted = inside_roi(boxes, slot.config.roi)
        step = self._track(slot, frame, boxes, scores)
        if step is not None and slot.config.tracking.count == "tracks":
            # confirmed tracks inside the ROI: seen in this pass, or missed for a few passes
            count = int((counted & (step.track_ids > 0)).sum()) + int(
                inside_roi(step.held, slot.config.roi).sum()
            )
        else:
            count = int(counted.sum())
        smoothed = slot.smoother.add(count)
        now = time.monotonic()
        slot.last_index = frame.index
        slot.next_due = now + slot.min_interval_s if slot.min_interval_s else 0.0
        slot.cam.detect_rate.tick(now)
        ids = step.track_ids if step is not None else np.zeros(len(boxes), dtype=np.int64)
        trails: tuple[tuple[int, tuple[tuple[float, float], ...]], ...] = ()
        if step is not None and slot.tracking is not None:
            seen = {int(i) for i in ids if i > 0}
            trails = tuple((k, tuple(v)) for k, v in slot.tracking.trails.items() if k in seen)
        slot.overlay = Overlay(boxes, counted, count, frame.index, smoothed,
                               None if step is None else ids, trails, step)  # fmt: skip
        detections = tuple(
            Detection(
                (float(b[0]), float(b[1]), float(b[2]), float(b[3]), float(b[4])),
                float(s),
                int(t) if t > 0 else None,
            )
            for b, s, t, inside in zip(boxes, scores, ids, counted, strict=True)
            if inside
        )
        snapshot = CountSnapshot(
            camera=slot.config.id,
            count=count,
            smoothed=smoothed,
            timestamp=frame.timestamp,
            frame=frame.index,
            detections=detections,
            latency_s=time.monotonic() - frame.arrival,
            zones=self._zones(step),
            lines=self._lines(step),
        )
        slot.cam.counters.detections_run += 1
        slot.cam.counts.publish(snapshot)
        for sink in self.sinks:
            try:
                sink(snapshot)
            except Exception:
                log.exception("a count sink failed (contained)")
