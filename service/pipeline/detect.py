"""The detection worker: one thread for every camera, batching the newest frames into one forward pass."""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.change import near_duplicate, thumbnail
from models.track import Visit, box_colours
from service.config.model import CameraConfig
from service.counting import CameraCounting
from service.hub import CameraHub
from service.pipeline.count import MedianSmoother, inside_roi
from service.pipeline.scoring import BatchDetector, Scoring, scoring_for
from service.pipeline.track import CameraTracking, TrackStep
from service.sources.frame import Frame, LatestFrame
from service.types import CountSnapshot, Detection, LineFigure, ZoneFigure, people_count

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Overlay:
    """The latest detections of one camera, as the annotator draws them (original pixels): the boxes
    at or over the counting threshold (a tracking camera's tracker sees lower ones too)."""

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
    counting: CameraCounting | None = None
    """The camera's auto lifecycle (``model.detector: auto``): while it ``uses_teacher``, the teacher
    worker counts it and the SARM worker leaves it alone; None: the SARM worker always counts it."""
    lock: threading.Lock = field(default_factory=threading.Lock)
    """Held while a pass's result is published (two workers may hand over a camera between passes)."""
    last_pass: float = 0.0
    """``time.monotonic()`` of the camera's last detection pass (carried counts are not passes)."""
    last_thumb: np.ndarray | None = None
    """``thumbnail`` of the frame of the last pass, when the worker gates (``max_carry_s``)."""
    last_scoring: Scoring | None = None
    """What ran that pass: a swap or a hand-over to the other worker is detected at once."""
    last_snapshot: CountSnapshot | None = None
    """The snapshot of the last pass: what a carried count repeats."""
    checked: tuple[int, np.ndarray | None, bool] = (-1, None, False)
    """``(frame index, its thumbnail, unchanged)`` of the last frame the gate looked at (once a frame)."""
    next_carry: float = 0.0
    """No carried count is published before this (``time.monotonic()``): at most one a pass's time."""

    @property
    def counts_with_teacher(self) -> bool:
        return self.counting is not None and self.counting.uses_teacher


SnapshotSink = Callable[[CountSnapshot], None]


def _visits_in(visits: Sequence[Visit], zone: str) -> tuple[tuple[int, float, float], ...]:
    """``(track id, entered, left)`` (seconds) of the ``visits`` that ended in ``zone``."""
    return tuple((v.track_id, v.enter_s, v.exit_s) for v in visits if v.zone == zone)


class DetectWorker:
    """Runs the detector as often as it can (or at ``detect_hz`` per camera) on each camera's newest frame.

    When several cameras have a new frame waiting, the ones that share a detector go through one
    ``detect_batch`` call (at most ``max_batch`` frames; with more cameras waiting, those served
    longest ago go first, so every camera is served in turn). ``detectors`` maps a slot's
    ``detector_key`` to its detector (``""``: ``detector``); ``swap(key, detector)`` replaces one
    between two passes, so new weights take over without a restart and without a gap in the video.
    A detector's ``conf_threshold`` when it is given is its counting threshold; when a camera of it
    tracks, it runs with its floor lowered to the tracker's low score (``scoring``, see
    ``service.pipeline.scoring``): the tracker gets every box, the rest of the pass only those at or
    over the counting threshold. Each result is scaled to original pixels, counted inside the
    camera's region of interest, smoothed, and published as a ``CountSnapshot`` on ``cam.counts``;
    ``sinks`` (the history store) get it too. A detector error is logged and counted, never fatal.
    When the worker stops, the zone visits still open end and go to the sinks (:meth:`_end_visits`).

    Change gating (``max_carry_s`` > 0, ``model.max_carry_s``): a camera whose due frame is a
    ``near_duplicate`` (``min_change``) of the frame of its last pass, compared as 64x64 grey
    thumbnails of the working frame (``models.change.thumbnail``, the same test the adaptation's
    frame collector skips still frames with), is not detected: its last pass is published again
    for the new frame, marked carried with its age (``CountSnapshot.carried_s``; no crossings or
    visits repeated), at most once a pass's time, and the pass goes to the cameras that changed.
    A camera is detected again once ``max_carry_s`` have gone by since its last pass whatever its
    picture, and at once after a swap or a hand-over between workers.
    """

    ends_visits = True
    """Whether this worker ends the open zone visits when it stops (one worker of a pipeline does)."""

    def __init__(
        self,
        detector: BatchDetector,
        slots: list[CameraSlot],
        *,
        sinks: Sequence[SnapshotSink] = (),
        max_batch: int = 8,
        wake: threading.Event | None = None,
        detectors: dict[str, BatchDetector] | None = None,
        name: str = "detect",
        max_carry_s: float = 0.0,
        min_change: float = 0.2,
    ) -> None:
        self.max_carry_s, self.min_change = max_carry_s, min_change
        """Change gating (``model.max_carry_s``, ``model.min_change``; 0: off)."""
        self.detectors: dict[str, BatchDetector] = {"": detector, **(detectors or {})}
        self.slots, self.sinks = slots, tuple(sinks)
        missing = {self.key_of(slot) for slot in slots} - set(self.detectors)
        if missing:
            raise KeyError(f"no detector for {sorted(missing)}")
        self.scoring: dict[str, Scoring] = {k: self._scoring(k, d) for k, d in self.detectors.items()}
        """What runs for each key, and the counting threshold its boxes are split by."""
        self.swaps = 0
        self.max_batch = max_batch
        self.wake = wake or threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.passes = 0
        self.errors = 0
        self.carried = 0
        """Counts carried instead of detected (the frame had not changed)."""
        self.batch_sizes: list[int] = []
        self.pass_s = 0.0
        """Seconds the last ``detect_batch`` took: a carried count is published at most this often."""

    @property
    def detector(self) -> BatchDetector:
        """The daemon-wide detector (key ``""``)."""
        return self.detectors[""]

    def key_of(self, slot: CameraSlot) -> str:
        """The key of the detector that counts ``slot`` on this worker."""
        return slot.detector_key

    def claims(self, slot: CameraSlot) -> bool:
        """Whether this worker counts ``slot`` now (the SARM worker: every camera not counting with the teacher)."""
        return not slot.counts_with_teacher

    def interval_s(self, slot: CameraSlot) -> float:
        """Least seconds between two of this worker's passes on ``slot`` (0: as fast as it can)."""
        return slot.min_interval_s

    def idle(self) -> bool:
        """Work to do when no camera is due (the teacher worker's audits); whether it did any."""
        return False

    def _scoring(self, key: str, detector: BatchDetector) -> Scoring:
        """How ``detector`` runs for the cameras of ``key``: its floor lowered if one of them tracks."""
        tracking = any(s.config.tracking.enabled for s in self.slots if self.key_of(s) == key)
        return scoring_for(detector, tracking=tracking)

    def swap(self, key: str, detector: BatchDetector) -> None:
        """Use ``detector`` for the cameras of ``key`` from the next pass on (the current one finishes);
        its ``conf_threshold`` now is their counting threshold from then on."""
        if key not in self.detectors:
            raise KeyError(key)
        scoring = self._scoring(key, detector)
        self.detectors = {**self.detectors, key: detector}
        self.scoring = {**self.scoring, key: scoring}  # one reference swap: no lock needed
        self.swaps += 1

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.wake.set()

    def join(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _ready(
        self, now: float
    ) -> tuple[list[tuple[CameraSlot, Frame]], list[tuple[CameraSlot, Frame]], float]:
        """Slots with a new frame due now; those whose due frame has not changed since their last
        pass and whose carried count is due (:meth:`_unchanged`); and how long until the next one
        is due (if none is)."""
        ready: list[tuple[CameraSlot, Frame]] = []
        carried: list[tuple[CameraSlot, Frame]] = []
        wait = 0.5
        for slot in self.slots:
            if not self.claims(slot):
                continue
            frame = slot.mailbox.peek()
            if frame is None or frame.index <= slot.last_index:
                continue
            if now < slot.next_due:
                wait = min(wait, slot.next_due - now)
                continue
            if self._unchanged(slot, frame, now):
                wait = min(wait, slot.last_pass + self.max_carry_s - now)
                if now >= slot.next_carry:
                    carried.append((slot, frame))
                else:
                    wait = min(wait, slot.next_carry - now)
                continue
            ready.append((slot, frame))
        # the longest waiting first: due earliest, then served longest ago (a camera whose newest
        # frame is always fresh must not lose to the others every time), then the oldest frame
        ready.sort(key=lambda item: (item[0].next_due, item[0].last_pass, item[1].arrival))
        return ready[: self.max_batch], carried, max(wait, 0.0)

    def _unchanged(self, slot: CameraSlot, frame: Frame, now: float) -> bool:
        """Whether ``frame`` is not to be detected: gating is on, this worker with the same detector
        ran the camera's last pass under ``max_carry_s`` ago, and the frame's ``thumbnail`` is a
        ``near_duplicate`` of that pass's (``min_change``). The thumbnail (64x64 grey, from the
        working frame) is computed once a frame, only for a frame due here."""
        if self.max_carry_s <= 0 or slot.last_thumb is None or now - slot.last_pass >= self.max_carry_s:
            return False
        if slot.last_scoring is not self.scoring.get(self.key_of(slot)):
            return False
        index, _, unchanged = slot.checked
        if index != frame.index:
            thumb = thumbnail(frame.image)
            unchanged = near_duplicate(thumb, slot.last_thumb, self.min_change)
            slot.checked = (frame.index, thumb, unchanged)
        return unchanged

    def _run(self) -> None:
        while not self._stop.is_set():
            self.wake.clear()
            ready, carried, wait = self._ready(time.monotonic())
            for slot, frame in carried:
                try:
                    self._carry(slot, frame)
                except Exception:
                    self.errors += 1
                    log.exception("camera %s: publishing a carried count failed (contained)", slot.config.id)
            if not ready:
                if not self.idle():
                    self.wake.wait(wait)
                continue
            scoring = self.scoring
            groups: dict[str, list[tuple[CameraSlot, Frame]]] = {}
            for item in ready:
                groups.setdefault(self.key_of(item[0]), []).append(item)
            for key, group in groups.items():
                try:
                    started = time.monotonic()
                    results = scoring[key].detector.detect_batch([frame.image for _, frame in group])
                    self.pass_s = time.monotonic() - started
                except Exception:
                    self.errors += 1
                    log.exception("detector failed on a batch of %d (contained; retrying in 1 s)", len(group))
                    self._stop.wait(1.0)
                    continue
                self.passes += 1
                self.batch_sizes = [*self.batch_sizes[-999:], len(group)]
                for (slot, frame), result in zip(group, results, strict=True):
                    try:
                        with slot.lock:
                            if frame.index > slot.last_index:  # the other worker may have been faster
                                self._publish(slot, frame, result, scoring[key])
                    except Exception:
                        self.errors += 1
                        log.exception("camera %s: publishing a count failed (contained)", slot.config.id)
        if self.ends_visits:
            self._end_visits()

    def _end_visits(self) -> None:
        """On the way out (this thread, after the last pass): end each camera's open zone visits at
        the time their people were last seen inside and hand them to the sinks, in a copy of the
        camera's latest snapshot (so the history keeps them; the hub is not told)."""
        for slot in self.slots:
            latest = slot.cam.counts.latest
            if slot.tracking is None or latest is None:
                continue
            visits = slot.tracking.end_visits()
            if not visits:
                continue
            zones = tuple(
                ZoneFigure(zone.id, 0, 0.0, 0.0, (), _visits_in(visits, zone.id))
                for zone in slot.config.zones
            )
            snapshot = dataclasses.replace(latest, zones=zones, lines=())
            for sink in self.sinks:
                try:
                    sink(snapshot)
                except Exception:
                    log.exception("a count sink failed on the last visits (contained)")

    @staticmethod
    def _zones(step: TrackStep | None) -> tuple[ZoneFigure, ...]:
        if step is None:
            return ()
        return tuple(
            ZoneFigure(
                z.zone, z.count, z.mean_dwell_s, z.max_dwell_s, z.track_ids, _visits_in(step.visits, z.zone)
            )
            for z in step.zones
        )

    @staticmethod
    def _lines(step: TrackStep | None) -> tuple[LineFigure, ...]:
        if step is None:
            return ()
        figures = []
        for line, (n_in, n_out) in step.totals.items():
            crossed = [c for c in step.crossings if c.line == line]
            figures.append(
                LineFigure(
                    line, n_in, n_out,
                    tuple((c.track_id, c.direction) for c in crossed), tuple(c.time_s for c in crossed),
                )
            )  # fmt: skip
        return tuple(figures)

    @staticmethod
    def _track(
        slot: CameraSlot, frame: Frame, boxes: np.ndarray, scores: np.ndarray, scoring: Scoring
    ) -> TrackStep | None:
        """Run the pass's boxes, every one, through the camera's tracker, lines and zones (None when
        tracking is off). The tracker takes its thresholds from ``scoring`` (again after a swap that
        changed them; its tracks stay)."""
        if not slot.config.tracking.enabled:
            return None
        if slot.tracking is None:
            width, height = frame.original_size
            if not width or not height:
                height, width = (round(v * frame.scale) for v in frame.image.shape[:2])
            slot.tracking = CameraTracking.from_config(
                slot.config, width, height, scoring.count_threshold, low_stage=scoring.low_stage
            )
            slot.tracking.restore_totals(slot.line_totals)
        elif slot.tracking.scores != (scoring.count_threshold, scoring.low_stage):
            slot.tracking.rescore(scoring.count_threshold, low_stage=scoring.low_stage)
        descriptors = None
        if slot.config.tracking.appearance:  # the colours under each box, read from the working frame
            working = boxes.copy()
            working[:, :4] /= frame.scale  # original pixels -> the working frame's
            descriptors = box_colours(frame.image, working)
        return slot.tracking.step(boxes, scores, frame.timestamp, descriptors)

    @staticmethod
    def _count(slot: CameraSlot, step: TrackStep | None, inside: np.ndarray, counted: np.ndarray) -> int:
        """The pass's raw count. With ``tracking.count: tracks``: the confirmed tracks inside the region
        of interest seen in this pass (``inside [N]``, every box of the pass, low scores too) or held;
        else the boxes counted (``counted [M]``: those at or over the counting threshold inside it)."""
        if step is not None and slot.config.tracking.count == "tracks":
            seen = int((inside & (step.track_ids > 0)).sum())
            return seen + int(inside_roi(step.held, slot.config.roi).sum())
        return int(counted.sum())

    @staticmethod
    def _over_count(
        scoring: Scoring, boxes: np.ndarray, scores: np.ndarray, inside: np.ndarray, ids: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The part of the pass's ``[N]`` arrays (boxes ``[N, 5]``) scoring at least the counting
        threshold: the arrays themselves when that is all of them (always with the floor not lowered)."""
        if not scoring.lowered:
            return boxes, scores, inside, ids
        keep = scores >= scoring.count_threshold
        if keep.all():
            return boxes, scores, inside, ids
        return boxes[keep], scores[keep], inside[keep], ids[keep]

    @staticmethod
    def _trails(slot: CameraSlot, ids: np.ndarray) -> tuple[tuple[int, tuple[tuple[float, float], ...]], ...]:
        """The trails (recent centres, original pixels) of the tracks with an id in ``ids``."""
        if slot.tracking is None:
            return ()
        seen = {int(i) for i in ids if i > 0}
        return tuple((k, tuple(v)) for k, v in slot.tracking.trails.items() if k in seen)

    def _publish(self, slot: CameraSlot, frame: Frame, result: Any, scoring: Scoring) -> None:
        """Track, count, draw and publish one camera's result of a pass. The tracker gets every box;
        the count (but for ``count: tracks``), the overlay, the snapshot's detections and the sinks
        only those at or over the counting threshold (``scoring.count_threshold``)."""
        boxes = np.array(result.boxes, dtype=np.float32).reshape(-1, 5)
        scores = np.asarray(result.scores, dtype=np.float32).reshape(-1)
        if frame.scale != 1.0:
            boxes[:, :4] *= frame.scale  # working pixels -> original pixels
        inside = inside_roi(boxes, slot.config.roi)
        step = self._track(slot, frame, boxes, scores, scoring)
        ids = step.track_ids if step is not None else np.zeros(len(boxes), dtype=np.int64)
        shown, shown_scores, counted, shown_ids = self._over_count(scoring, boxes, scores, inside, ids)
        count = self._count(slot, step, inside, counted)
        smoothed = slot.smoother.add(count)
        now = time.monotonic()
        slot.last_index = frame.index
        interval = self.interval_s(slot)
        slot.next_due = now + interval if interval else 0.0
        slot.cam.detect_rate.tick(now)
        trails = self._trails(slot, shown_ids) if step is not None else ()
        slot.overlay = Overlay(shown, counted, count, frame.index, smoothed,
                               None if step is None else shown_ids, trails, step)  # fmt: skip
        detections = tuple(
            Detection(
                (float(b[0]), float(b[1]), float(b[2]), float(b[3]), float(b[4])),
                float(s),
                int(t) if t > 0 else None,
            )
            for b, s, t, within in zip(shown, shown_scores, shown_ids, counted, strict=True)
            if within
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
        self._passed(slot, frame, snapshot, scoring, now)
        self._emit(slot, snapshot)

    def _passed(
        self, slot: CameraSlot, frame: Frame, snapshot: CountSnapshot, scoring: Scoring, now: float
    ) -> None:
        """Remember the pass for the gate: when, with what, its snapshot and (gating on) its thumbnail."""
        slot.last_pass, slot.last_scoring, slot.last_snapshot = now, scoring, snapshot
        slot.next_carry = now + max(self.interval_s(slot), self.pass_s)
        if self.max_carry_s > 0:
            index, thumb, _ = slot.checked
            slot.last_thumb = thumb if index == frame.index and thumb is not None else thumbnail(frame.image)
        else:
            slot.last_thumb = None

    def _carry(self, slot: CameraSlot, frame: Frame) -> None:
        """Publish the camera's last pass again for ``frame``, which has not changed since: its count
        (through the smoother, as a pass would), boxes, zones and lines stand, marked carried with
        their age; its crossings and ended visits are not repeated. No detection runs."""
        with slot.lock:
            last = slot.last_snapshot
            if last is None or frame.index <= slot.last_index:  # the other worker may have been faster
                return
            now = time.monotonic()
            smoothed = slot.smoother.add(last.count)
            snapshot = dataclasses.replace(
                last,
                smoothed=smoothed,
                timestamp=frame.timestamp,
                frame=frame.index,
                latency_s=now - frame.arrival,
                zones=tuple(dataclasses.replace(z, visits=()) for z in last.zones),
                lines=tuple(dataclasses.replace(x, crossings=(), crossed_at=()) for x in last.lines),
                carried_s=now - slot.last_pass,
            )
            slot.last_index = frame.index
            slot.next_carry = now + max(self.interval_s(slot), self.pass_s)
            if slot.overlay is not None:
                slot.overlay = dataclasses.replace(slot.overlay, frame=frame.index, smoothed=smoothed)
            self.carried += 1
            slot.cam.counters.detections_carried += 1
            self._emit(slot, snapshot)

    def _emit(self, slot: CameraSlot, snapshot: CountSnapshot) -> None:
        """Publish ``snapshot`` on the camera's hub and hand it to the sinks (contained)."""
        slot.cam.counts.publish(snapshot)
        for sink in self.sinks:
            try:
                sink(snapshot)
            except Exception:
                log.exception("a count sink failed (contained)")
