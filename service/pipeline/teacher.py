"""The teacher worker: counts the cameras that are learning (``model.detector: auto``) and audits the
proven ones, on its own thread, so a teacher pass (about a second on 2 cores) never holds up SARM's.

It is a ``DetectWorker`` whose cameras are those counting with the teacher (``CameraSlot.
counts_with_teacher``), one frame a pass, each camera at most ``teacher_hz`` times a second and the
one that waited longest first (so several learning cameras share it fairly), and, as the SARM worker,
a camera whose picture has not changed since its last teacher pass only every ``model.max_carry_s``
(its count carried meanwhile). When no camera is due it
audits one proven camera whose audit is due: SARM (the camera's detector, as the SARM worker runs it)
and the teacher on the same newest frame, the two sets of boxes handed to the camera's lifecycle;
where the teacher is unreliable (a dark or noisy frame) the audit abstains. The thread runs at a
lower priority than the SARM worker (``TEACHER_NICE``): SARM's counts come first.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence

from service.config.model import AutoConfig
from service.counting import AuditFrame, FloorTeacher, teacher_unreliable
from service.pipeline.detect import CameraSlot, DetectWorker, SnapshotSink
from service.sources.frame import Frame
from service.sources.priority import lower_current_thread

log = logging.getLogger(__name__)

TEACHER_NICE = 2
"""Niceness added to the teacher worker's thread (the SARM worker's is 0, the frame path's 5)."""


class TeacherWorker(DetectWorker):
    """See the module docstring. ``sarm`` is the pipeline's SARM worker (its detectors audit)."""

    ends_visits = False

    def __init__(
        self,
        teacher: FloorTeacher,
        slots: list[CameraSlot],
        sarm: DetectWorker,
        auto: AutoConfig,
        *,
        sinks: Sequence[SnapshotSink] = (),
        wake: threading.Event | None = None,
        nice: int = TEACHER_NICE,
        max_carry_s: float = 0.0,
        min_change: float = 0.2,
    ) -> None:
        super().__init__(
            teacher, slots, sinks=sinks, max_batch=1, wake=wake, name="teacher",
            max_carry_s=max_carry_s, min_change=min_change,
        )  # fmt: skip
        self.teacher, self.sarm, self.auto, self.nice = teacher, sarm, auto, nice
        self.audits = 0
        self.abstained = 0

    def key_of(self, slot: CameraSlot) -> str:
        return ""

    def claims(self, slot: CameraSlot) -> bool:
        return slot.counts_with_teacher

    def interval_s(self, slot: CameraSlot) -> float:
        return 1.0 / self.auto.teacher_hz

    def _run(self) -> None:
        lower_current_thread(self.nice)
        super()._run()

    def idle(self) -> bool:
        now = time.monotonic()
        for slot in self.slots:
            counting = slot.counting
            if counting is None or not counting.audit_due(now):
                continue
            frame = slot.mailbox.peek()
            if frame is None:
                continue
            self.audit(slot, frame)
            return True
        return False

    def audit(self, slot: CameraSlot, frame: Frame) -> None:
        """Audit ``slot`` on ``frame``: both detectors on its image, or an abstention (contained)."""
        counting = slot.counting
        assert counting is not None
        reason = teacher_unreliable(
            frame.image, min_brightness=self.auto.min_brightness, max_noise=self.auto.max_noise
        )
        if reason is not None:
            self.abstained += 1
            counting.abstain(reason)
            return
        scoring = self.sarm.scoring.get(self.sarm.key_of(slot))
        if scoring is None:
            counting.abstain("no SARM detector for this camera")
            return
        try:
            sarm = scoring.detector.detect_batch([frame.image])[0]
            teacher = self.teacher.detect_all([frame.image])[0]
        except Exception as err:
            self.errors += 1
            log.exception("camera %s: audit failed (contained)", slot.config.id)
            counting.abstain(f"the audit failed: {err}")
            return
        self.audits += 1
        counting.sarm_conf = scoring.count_threshold
        counting.audit(AuditFrame(sarm.boxes, sarm.scores, teacher.boxes, teacher.scores, time.time()))
