"""``CameraCounting``: learning -> proven when the adapted weights agree, proven -> drifted when the
audits disagree, and a restart that keeps the phase (state on disk)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from service.config.model import AutoConfig
from service.counting import AuditFrame, CameraCounting, nearer_the_bar
from service.types import Agreement, CountingPhase, CountingStatus

BOXES = np.array([[100, 100, 30, 60, 0], [300, 120, 30, 60, 30]], dtype=np.float32)
AGREE = AuditFrame(BOXES, np.array([0.9, 0.9], np.float32), BOXES, np.array([0.9, 0.9], np.float32))
DISAGREE = AuditFrame(BOXES[:0], np.zeros(0, np.float32), BOXES, np.array([0.9, 0.9], np.float32))


def counting(folder: Path, **kw: object) -> tuple[CameraCounting, list[CountingStatus]]:
    seen: list[CountingStatus] = []
    args: dict[str, object] = {
        "sarm_conf": 0.5,
        "teacher_conf": 0.35,
        "teacher_floor": 0.2,
        "publish": seen.append,
    }
    args.update(kw)
    return CameraCounting("cam0", AutoConfig(audit_window=4, audit_interval_s=60), folder, **args), seen  # type: ignore[arg-type]


def test_a_camera_learns_with_the_teacher_until_its_adapted_weights_agree(tmp_path: Path) -> None:
    c, seen = counting(tmp_path)
    assert c.phase is CountingPhase.LEARNING and c.uses_teacher and c.status.detector == "teacher"
    assert "learning this camera" in c.status.reason

    assert not c.adapted(Agreement(0.70, 0.3, 10))  # under min_agreement 0.8
    assert c.phase is CountingPhase.LEARNING and c.uses_teacher
    assert c.status.agreement.ap50 == 0.70 and "needs 0.8" in c.status.reason
    assert not c.adapted(Agreement(0.95, 0.8, 10))  # no bias measured: the count error, over 0.5
    assert not c.adapted(Agreement(0.95, 1.4, 10, count_bias=-0.9))  # SARM counts 0.9 too few a frame
    assert not c.passes(Agreement(0.95, 0.8, 10, count_bias=0.6))
    assert c.passes(Agreement(0.95, 0.9, 10, count_bias=-0.2))  # some noise, no bias: passes
    assert not c.passes(Agreement(0.95, 1.6, 10, count_bias=-0.2))  # too noisy (max_count_mae 1.5)

    assert c.adapted(Agreement(0.91, 0.2, 10))
    assert c.phase is CountingPhase.PROVEN and not c.uses_teacher and c.status.detector == "sarm"
    assert seen[-1].phase is CountingPhase.PROVEN and seen[-1].agreement.frames == 10
    assert "held-back" in c.status.reason


def test_audits_that_disagree_send_a_proven_camera_back_to_the_teacher(tmp_path: Path) -> None:
    drifts: list[list[AuditFrame]] = []
    c, _ = counting(tmp_path, on_drift=drifts.append)
    c.adapted(Agreement(0.9, 0.1, 10))
    c.audit(AGREE)
    c.audit(AGREE)
    assert c.phase is CountingPhase.PROVEN and c.status.agreement.frames == 2
    assert "over the last 2 checks" in c.status.reason
    c.audit(DISAGREE)  # 3 of a window of 4: judged from half full on (rolling AP50 now under the bar)
    assert c.phase is CountingPhase.DRIFTED and c.uses_teacher and drifts
    assert drifts[0][0] is DISAGREE  # the worst frame first
    assert "learning it again" in c.status.reason
    c.audit(DISAGREE)  # a drifted camera is not audited any more
    assert c.status.agreement.frames == 0
    assert c.adapted(Agreement(0.9, 0.1, 10)) and c.phase is CountingPhase.PROVEN


def test_an_abstained_audit_leaves_the_window_alone(tmp_path: Path) -> None:
    c, _ = counting(tmp_path)
    c.adapted(Agreement(0.9, 0.1, 10))
    c.abstain("too dark for the teacher")
    assert (
        c.phase is CountingPhase.PROVEN and c.status.audits_skipped == 1 and c.status.agreement.frames == 10
    )
    assert not c.audit_due(0.0)  # the next audit waits a whole interval


def test_a_restart_keeps_the_phase_and_the_audit_window(tmp_path: Path) -> None:
    c, _ = counting(tmp_path)
    c.adapted(Agreement(0.9, 0.1, 10))
    c.audit(AGREE)
    again, _ = counting(tmp_path)
    assert again.phase is CountingPhase.PROVEN and again.status.agreement.frames == 1
    assert [h["phase"] for h in again.history][-1] == "proven"
    gone, _ = counting(tmp_path, sarm_ready=False)  # the adapted weights are missing now
    assert gone.phase is CountingPhase.LEARNING and gone.uses_teacher


def test_unreadable_state_starts_learning_and_a_missing_teacher_counts_with_sarm(tmp_path: Path) -> None:
    (tmp_path / "counting.json").write_text("{not json")
    c, _ = counting(tmp_path)
    assert c.phase is CountingPhase.LEARNING
    alone, _ = counting(tmp_path / "b", teacher=False, teacher_problem="no model file")
    assert (
        not alone.uses_teacher and alone.status.detector == "sarm" and "no model file" in alone.status.reason
    )
    assert not alone.audit_due(1e12)


def test_a_round_nearer_the_bar_is_kept_though_its_ap50_gain_is_small() -> None:
    start = Agreement(0.848, 1.6, 10, count_bias=-1.0)
    assert nearer_the_bar(start, Agreement(0.854, 1.1, 10, count_bias=-0.7), 0.02)  # counts nearer
    assert not nearer_the_bar(start, Agreement(0.854, 1.7, 10, count_bias=-1.0), 0.02)  # nothing gained
    assert nearer_the_bar(start, Agreement(0.87, 2.0, 10, count_bias=-1.5), 0.02)  # AP50 up by min_gain
    assert not nearer_the_bar(start, Agreement(0.80, 0.5, 10, count_bias=0.0), 0.02)  # AP50 fell
    assert nearer_the_bar(Agreement(None, None, 0), Agreement(0.5, 2.0, 10), 0.02)  # nothing measured before
