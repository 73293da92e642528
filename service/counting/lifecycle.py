"""``CameraCounting``: which detector counts one camera under ``model.detector: auto``, and why.

Phases (``service.types.CountingPhase``):

- **learning**: the teacher counts (about 1 pass a second on 2 cores; the tracker carries its boxes
  between passes). The camera's ``SiteAdapter`` collects frames and fine-tunes SARM on them in a
  low-priority process; after each round it calls :meth:`CameraCounting.adapted` with the adapted
  weights' agreement with the teacher on the held-back frames. At ``min_agreement`` AP50 or over and
  within ``max_count_error`` the camera is **proven**; else it stays learning and the adapter goes on
  with another round, from the weights it has.
- **proven**: SARM counts at full rate. Every ``audit_interval_s`` the teacher worker runs both
  detectors on one frame (:meth:`audit`, or :meth:`abstain` where the teacher is unreliable, see
  ``service.counting.agreement``). Once half the window is filled, a rolling agreement under the bar
  sends the camera to **drifted**: the teacher counts again, and the adapter learns again from fresh
  frames, the disagreeing ones first (``on_drift``).
- **drifted** behaves as learning until the next round proves the camera again.

When the teacher is not available (it did not load), SARM counts whatever the phase, and the status
says why. The phase, the audit window and the phase changes (``history``, for the lifecycle figure)
are kept in ``{data_dir}/adaptation/{camera}/counting.json``, so a restart goes on where it was.
Thread-safe: the adapter's thread, the teacher worker and the API read and write it.
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from service.config.model import AutoConfig
from service.counting.agreement import AuditFrame, window_agreement
from service.types import Agreement, CountingPhase, CountingStatus

log = logging.getLogger(__name__)

HISTORY_LIMIT = 500
"""Phase changes and agreement readings kept in ``counting.json`` (oldest dropped)."""
DISAGREEING_KEPT = 8
"""Frames of the audit window the camera learns from first after a drift (the worst ones)."""

StatusSink = Callable[[CountingStatus], None]


def nearer_the_bar(before: Agreement, after: Agreement, min_gain: float) -> bool:
    """Whether a round's weights (``after``) are nearer the bar than its starting ones (``before``,
    the same held-back frames): AP50 up by ``min_gain``, or AP50 down by less than that and SARM's
    count nearer the teacher's (bias and absolute difference summed). Once a camera's AP50 is at
    the bar its counts are what it lacks, and a round that brings them closer is kept, not thrown
    away for gaining under ``min_gain`` AP50."""
    if before.ap50 is None or after.ap50 is None:
        return after.ap50 is not None
    if after.ap50 - before.ap50 >= min_gain:
        return True
    if after.ap50 < before.ap50 - min_gain:
        return False

    def miss(a: Agreement) -> float:
        bias = a.count_bias if a.count_bias is not None else a.count_error
        return math.inf if bias is None or a.count_error is None else abs(bias) + a.count_error

    return miss(after) < miss(before)


def passes(agreement: Agreement, cfg: AutoConfig) -> bool:
    """Whether ``agreement`` is at the bar of ``cfg``: AP50 at least ``min_agreement`` and SARM's count
    at most ``max_count_error`` a frame over or under the teacher's on average (``count_bias``; the
    mean absolute error, never smaller, where a record has no bias); an unmeasured figure does not
    pass. The bias, not the absolute error, because the teacher's own count is noisy frame to frame:
    on the office camera's held-back frames its confident count went 5-9 for a room of 7-8 people, and
    an adapted SARM that counted the hand-labelled frames as well as the teacher (error 0.67 a frame
    each) differed from it by 1.6 a frame, the same at every point of its training. The counts are
    those the adaptation checked against the teacher's refined across bursts (``adaptation.burst``),
    less noisy; the absolute error is still bounded, loosely (``max_count_mae``: docs/LIFECYCLE.md)."""
    count = agreement.count_bias if agreement.count_bias is not None else agreement.count_error
    return (
        agreement.ap50 is not None
        and count is not None
        and agreement.count_error is not None
        and agreement.ap50 >= cfg.min_agreement
        and abs(count) <= cfg.max_count_error
        and agreement.count_error <= cfg.max_count_mae
    )


class CameraCounting:
    """The auto lifecycle of one camera (see the module docstring).

    Args:
        camera_id: the camera; cfg: ``model.auto``; folder: its adaptation folder (created).
        sarm_conf: the counting threshold of the camera's SARM weights; teacher_conf/teacher_floor:
            the teacher's counting threshold and the floor under which its boxes are not shown to the
            agreement at all (between the two: ignored).
        teacher: whether the teacher is available (False: SARM counts, ``reason`` says why).
        learns: whether the camera adapts (``adaptation.enabled``); without, a learning camera stays so.
        sarm_ready: whether the camera's SARM weights are the adapted ones a proven phase was reached
            with (False after a restart that found them missing: back to learning).
        publish: called with every new status (the hub's topic).
    """

    def __init__(
        self,
        camera_id: str,
        cfg: AutoConfig,
        folder: Path,
        *,
        sarm_conf: float,
        teacher_conf: float,
        teacher_floor: float,
        teacher: bool = True,
        teacher_problem: str = "",
        learns: bool = True,
        sarm_ready: bool = True,
        publish: StatusSink | None = None,
        on_drift: Callable[[list[AuditFrame]], None] | None = None,
        start_proven: str = "",
    ) -> None:
        self.camera_id, self.cfg, self.folder = camera_id, cfg, folder
        self.sarm_conf, self.teacher_conf, self.teacher_floor = sarm_conf, teacher_conf, teacher_floor
        self.teacher, self.teacher_problem, self.learns = teacher, teacher_problem, learns
        self.publish, self.on_drift = publish, on_drift
        self.path = folder / "counting.json"
        folder.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._window: deque[AuditFrame] = deque(maxlen=cfg.audit_window)
        self.history: list[dict[str, Any]] = []
        self._phase = CountingPhase.LEARNING
        self._since = time.time()
        self._held_back = Agreement()
        self._skipped = 0
        self._next_audit = 0.0
        self._restore(sarm_ready)
        if start_proven and self._phase is not CountingPhase.PROVEN:
            self._change(CountingPhase.PROVEN, start_proven)
        if not self.history:
            self._record(self._phase, "started", None)
        self.status = self._status()
        self._save()

    # -- state ------------------------------------------------------------------------------------
    @property
    def phase(self) -> CountingPhase:
        return self._phase

    @property
    def uses_teacher(self) -> bool:
        """Whether the teacher counts this camera now (learning or drifted, and the teacher loaded)."""
        return self.teacher and self._phase is not CountingPhase.PROVEN

    def _status(self) -> CountingStatus:
        detector = "teacher" if self.uses_teacher else "sarm"
        if self._phase is CountingPhase.PROVEN:
            agreement = self._rolling() if self._window else self._held_back
        else:
            agreement = self._held_back
        return CountingStatus(detector, self._phase, agreement, self._since, self._reason(agreement),
                              self._skipped)  # fmt: skip

    def _rolling(self) -> Agreement:
        return window_agreement(
            list(self._window), sarm_conf=self.sarm_conf, teacher_conf=self.teacher_conf,
            teacher_floor=self.teacher_floor,
        )  # fmt: skip

    def _reason(self, agreement: Agreement) -> str:
        if not self.teacher:
            return f"counting with SARM: the teacher is not available ({self.teacher_problem})"
        if self._phase is CountingPhase.PROVEN:
            if self._window:
                return (f"counting with SARM, {_fmt(agreement.ap50)} agreement with the teacher over the last "
                        f"{agreement.frames} checks")  # fmt: skip
            return (
                f"counting with SARM, {_fmt(agreement.ap50)} agreement with the teacher on held-back frames"
            )
        if not self.learns:
            return "counting with the teacher: learning is off (adaptation.enabled: false)"
        prefix = (
            "the camera changed; learning it again"
            if self._phase is CountingPhase.DRIFTED
            else "learning this camera"
        )
        if agreement.frames:
            return (f"{prefix}: SARM agrees {_fmt(agreement.ap50)} (needs {self.cfg.min_agreement:g}); "
                    "counting with the teacher")  # fmt: skip
        return f"{prefix}; counting with the teacher"

    def _changed(self) -> None:
        self.status = self._status()
        self._save()
        if self.publish is not None:
            try:
                self.publish(self.status)
            except Exception:
                log.exception("camera %s: publishing the counting status failed (contained)", self.camera_id)

    def _change(self, phase: CountingPhase, reason: str, agreement: Agreement | None = None) -> None:
        if phase is not self._phase:
            log.warning("camera %s: counting phase %s -> %s: %s", self.camera_id, self._phase, phase, reason)
        self._phase, self._since = phase, time.time()
        self._record(phase, reason, agreement)

    def _record(self, phase: CountingPhase, event: str, agreement: Agreement | None) -> None:
        entry: dict[str, Any] = {"at": time.time(), "phase": str(phase), "event": event}
        if agreement is not None:
            entry.update(
                ap50=agreement.ap50,
                count_error=agreement.count_error,
                count_bias=agreement.count_bias,
                frames=agreement.frames,
            )
        self.history = [*self.history[-(HISTORY_LIMIT - 1) :], entry]

    # -- events -----------------------------------------------------------------------------------
    def passes(self, agreement: Agreement) -> bool:
        """Whether ``agreement`` is at this camera's bar (``model.auto``)."""
        return passes(agreement, self.cfg)

    def adapted(self, agreement: Agreement) -> bool:
        """A round of adaptation ended with ``agreement`` on its held-back frames: the camera is proven
        when it passes the bar (the adapter then swaps the weights in). Returns whether it passed."""
        with self._lock:
            self._held_back = agreement
            ok = passes(agreement, self.cfg)
            if ok:
                self._window.clear()
                self._next_audit = time.monotonic() + self.cfg.audit_interval_s
                self._change(CountingPhase.PROVEN, "adapted weights agree with the teacher", agreement)
            else:
                self._record(self._phase, "adapted weights short of the bar", agreement)
            self._changed()
            return ok

    def forget(self, reason: str) -> None:
        """The adapted weights are gone (deleted, corrupt): back to learning."""
        with self._lock:
            if self._phase is CountingPhase.PROVEN:
                self._change(CountingPhase.LEARNING, reason)
            self._held_back = Agreement()
            self._window.clear()
            self._changed()

    def audit_due(self, now: float) -> bool:
        """Whether the teacher worker should audit this camera at ``now`` (``time.monotonic()``)."""
        return self.teacher and self._phase is CountingPhase.PROVEN and now >= self._next_audit

    def abstain(self, reason: str) -> None:
        """The audit of this interval abstains: the teacher is unreliable on what the camera sees now."""
        with self._lock:
            self._next_audit = time.monotonic() + self.cfg.audit_interval_s
            self._skipped += 1
            log.info("camera %s: audit skipped: %s", self.camera_id, reason)
            self.status = self._status()

    def audit(self, frame: AuditFrame) -> None:
        """One audited frame: into the rolling window; the camera drifts when the window, at least half
        full, is under the bar."""
        drifted: list[AuditFrame] = []
        with self._lock:
            self._next_audit = time.monotonic() + self.cfg.audit_interval_s
            if self._phase is not CountingPhase.PROVEN:
                return
            self._window.append(frame)
            rolling = self._rolling()
            judged = len(self._window) >= math.ceil(self.cfg.audit_window / 2)
            if judged and not passes(rolling, self.cfg):
                drifted = self._worst(DISAGREEING_KEPT)
                self._window.clear()
                self._held_back = Agreement()
                self._change(CountingPhase.DRIFTED, "the audits fell under the agreement bar", rolling)
            self._changed()
        if drifted and self.on_drift is not None:
            self.on_drift(drifted)

    def _worst(self, n: int) -> list[AuditFrame]:
        """The ``n`` audited frames whose counts differ most (the frames to learn from first)."""

        def disagreement(f: AuditFrame) -> int:
            sarm = int((f.sarm_scores >= self.sarm_conf).sum())
            return abs(sarm - int((f.teacher_scores >= self.teacher_conf).sum()))

        return sorted(self._window, key=disagreement, reverse=True)[:n]

    # -- disk -------------------------------------------------------------------------------------
    def _save(self) -> None:
        doc = {
            "phase": str(self._phase), "since": self._since, "held_back": self._held_back.to_json(),
            "window": [f.to_json() for f in self._window], "history": self.history, "skipped": self._skipped,
        }  # fmt: skip
        partial = self.path.with_suffix(".json.part")
        try:
            partial.write_text(json.dumps(doc))
            os.replace(partial, self.path)
        except OSError as err:
            log.warning("camera %s: counting state not saved: %s", self.camera_id, err)

    def _restore(self, sarm_ready: bool) -> None:
        try:
            doc = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return
        if not isinstance(doc, dict):
            return
        try:
            phase = CountingPhase(doc.get("phase", "learning"))
            held = doc.get("held_back") or {}
            self._held_back = Agreement(
                held.get("ap50"), held.get("count_error"), int(held.get("frames", 0)), held.get("count_bias")
            )
            self._window.extend(AuditFrame.from_json(f) for f in doc.get("window", []) if isinstance(f, dict))
            self.history = [h for h in doc.get("history", []) if isinstance(h, dict)][-HISTORY_LIMIT:]
            self._since = float(doc.get("since", time.time()))
            self._skipped = int(doc.get("skipped", 0))
        except (ValueError, TypeError, AttributeError) as err:
            log.warning("camera %s: counting state %s unreadable (%s): learning from the start",
                        self.camera_id, self.path, err)  # fmt: skip
            return
        self._phase = phase
        if phase is CountingPhase.PROVEN and not sarm_ready:
            self._window.clear()
            self._held_back = Agreement()
            self._change(CountingPhase.LEARNING, "the adapted weights are gone")


def _fmt(value: float | None) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{value:.2f}"
