"""The audit's agreement (SARM against the teacher over a window) and when the teacher is not trusted."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from service.counting import AuditFrame, teacher_unreliable, window_agreement

PEOPLE = np.array([[100, 100, 30, 60, 0], [300, 120, 30, 60, 30], [200, 300, 30, 60, 90]], dtype=np.float32)


def frame(
    sarm: np.ndarray, sarm_scores: list[float], teacher: np.ndarray, teacher_scores: list[float]
) -> AuditFrame:
    return AuditFrame(sarm, np.array(sarm_scores, np.float32), teacher, np.array(teacher_scores, np.float32))


def test_identical_boxes_agree_fully_and_a_missed_person_costs_ap_and_count() -> None:
    same = frame(PEOPLE, [0.9, 0.8, 0.7], PEOPLE, [0.9, 0.9, 0.9])
    full = window_agreement([same, same], sarm_conf=0.5, teacher_conf=0.35)
    assert full.ap50 == pytest.approx(1.0) and full.count_error == 0 and full.frames == 2

    missed = frame(PEOPLE[:2], [0.9, 0.8], PEOPLE, [0.9, 0.9, 0.9])
    worse = window_agreement([same, missed], sarm_conf=0.5, teacher_conf=0.35)
    assert worse.ap50 is not None and worse.ap50 < 0.9
    assert worse.count_error == pytest.approx(0.5) and worse.count_bias == pytest.approx(-0.5)


def test_teacher_boxes_under_its_threshold_are_ignored_not_missed() -> None:
    """A box the teacher is unsure of (between its floor and its threshold) is neither a miss when
    SARM leaves it out nor a false box when SARM finds it."""
    unsure = frame(PEOPLE[:2], [0.9, 0.8], PEOPLE, [0.9, 0.9, 0.25])
    found = frame(PEOPLE, [0.9, 0.8, 0.7], PEOPLE, [0.9, 0.9, 0.25])
    for f in (unsure, found):
        a = window_agreement([f], sarm_conf=0.75, teacher_conf=0.35, teacher_floor=0.2)
        assert a.ap50 == pytest.approx(1.0)
    assert window_agreement([unsure], sarm_conf=0.5, teacher_conf=0.35).count_error == 0
    # SARM finding the unsure one counts on neither side either
    assert window_agreement([found], sarm_conf=0.5, teacher_conf=0.35, teacher_floor=0.2).count_error == 0


def test_an_audit_frame_survives_its_json_form() -> None:
    f = frame(PEOPLE, [0.9, 0.8, 0.7], PEOPLE[:1], [0.6])
    back = AuditFrame.from_json(f.to_json())
    assert np.allclose(back.sarm_boxes, f.sarm_boxes, atol=0.01) and np.allclose(back.teacher_scores, [0.6])
    empty = AuditFrame.from_json({"sarm": [], "teacher": []})
    assert empty.sarm_boxes.shape == (0, 5) and empty.teacher_scores.shape == (0,)


def test_the_teacher_is_not_trusted_on_dark_or_noisy_frames() -> None:
    rng = np.random.default_rng(0)
    lit = np.full((256, 256, 3), 40, np.uint8)
    lit[64:192, 64:192] = 200  # a bright room with dark corners
    assert teacher_unreliable(lit, min_brightness=80, max_noise=4) is None
    dark = (lit * 0.2).astype(np.uint8)
    assert "too dark" in (teacher_unreliable(dark, min_brightness=80, max_noise=4) or "")
    noisy = np.clip(lit + rng.normal(0, 30, lit.shape), 0, 255).astype(np.uint8)
    assert "too noisy" in (teacher_unreliable(noisy, min_brightness=80, max_noise=4) or "")


def test_on_real_frames_the_gate_trusts_lit_rooms_and_abstains_on_the_same_rooms_darkened(
    real_dir: Path,
) -> None:
    """Measured where it matters: the real frames as they are (the teacher's AP50 0.96 there) pass,
    the same frames made dark and noisy (its AP50 0.48) are refused, at the default settings."""
    from models.teacher.measure import darken
    from service.config.model import AutoConfig

    cfg = AutoConfig()
    office = sorted((real_dir / "unlabelled" / "office").glob("frame_*.jpg"))[:3]
    frames = [real_dir / "Lunch2_000001.jpg", real_dir / "ytb_000001.jpg", *office]
    for i, path in enumerate(f for f in frames if f.is_file()):
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        assert (
            teacher_unreliable(image, min_brightness=cfg.min_brightness, max_noise=cfg.max_noise) is None
        ), path
        dark = darken(image, seed=i)
        assert teacher_unreliable(dark, min_brightness=cfg.min_brightness, max_noise=cfg.max_noise), path
