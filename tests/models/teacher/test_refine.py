"""Teacher labels refined across a burst (``models.teacher.refine``): gaps filled, flickers dropped,
tracks rescored; on detections written out here (the teacher itself: ``test_label_bursts.py``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models.boxes import angle_difference
from models.teacher.refine import BurstFrame, RefineConfig, refine_burst

SIZE = 1000
WALKER = np.array([600.0, 300.0, 40.0, 110.0, 88.0])
"""A person walking right by 6 px a frame, the box turning by 1 degree a frame across the +-90 wrap."""
SITTER = np.array([300.0, 650.0, 50.0, 90.0, -30.0])


def _walker(frame: int) -> np.ndarray:
    return WALKER + np.array([6.0 * frame, 0.0, 0.0, 0.0, frame])


def _burst(seen: dict[int, list[tuple[np.ndarray, float]]], frames: int = 5) -> list[BurstFrame]:
    out = []
    for f in range(frames):
        rows = seen.get(f, [])
        boxes = np.array([b for b, _ in rows]).reshape(-1, 5)
        out.append(BurstFrame(boxes, np.array([s for _, s in rows]), float(f)))
    return out


def test_a_person_missed_in_the_middle_frame_gets_a_filled_box_there() -> None:
    seen = {f: [(_walker(f), 0.8), (SITTER, 0.6)] for f in (0, 1, 3, 4)}
    seen[2] = [(SITTER, 0.6)]
    refined = refine_burst(_burst(seen), SIZE, SIZE)
    middle = refined[2]
    assert middle.sources == ["teacher", "filled"]
    filled = middle.boxes[1]
    np.testing.assert_allclose(filled[:4], _walker(2)[:4], atol=1e-6)  # halfway between frames 1 and 3
    turn = angle_difference(torch.tensor(filled[4]), torch.tensor(_walker(2)[4], dtype=torch.float64))
    assert float(turn) == pytest.approx(0.0, abs=1e-6)  # 89 and 91 (-89): 90, not 0
    assert middle.scores[1] == pytest.approx(0.8)
    assert all(r.sources == ["teacher", "teacher"] for k, r in enumerate(refined) if k != 2)


def test_a_fill_weighs_its_neighbours_by_time_and_holds_at_the_ends() -> None:
    seen = {0: [(_walker(0), 0.9)], 3: [(_walker(3), 0.9)], 4: [(_walker(4), 0.9)]}
    frames = _burst(seen)
    refined = refine_burst(frames, SIZE, SIZE)
    np.testing.assert_allclose(refined[1].boxes[0, :2], _walker(1)[:2], atol=1e-6)  # a third of the way
    np.testing.assert_allclose(refined[2].boxes[0, :2], _walker(2)[:2], atol=1e-6)
    late = [BurstFrame(f.boxes, f.scores, t) for f, t in zip(frames, [0.0, 2.0, 2.5, 3.0, 4.0], strict=True)]
    np.testing.assert_allclose(refine_burst(late, SIZE, SIZE)[1].boxes[0, :2], _walker(2)[:2], atol=1e-6)
    before = refine_burst(_burst({f: [(_walker(f), 0.9)] for f in (2, 3, 4)}), SIZE, SIZE)
    held = before[0].boxes[0]  # nothing before: the first box held
    np.testing.assert_allclose(held[:4], _walker(2)[:4])
    assert abs((held[4] - _walker(2)[4]) % 180.0) < 1e-9
    assert before[0].sources == before[1].sources == ["filled"]


def test_a_box_seen_in_one_frame_is_dropped() -> None:
    seen = {f: [(SITTER, 0.7)] for f in range(5)}
    seen[3] = [(SITTER, 0.7), (np.array([800.0, 500.0, 40.0, 100.0, 10.0]), 0.95)]
    refined = refine_burst(_burst(seen), SIZE, SIZE)
    assert [len(r.boxes) for r in refined] == [1, 1, 1, 1, 1]
    np.testing.assert_allclose(refined[3].boxes[0], SITTER)
    kept = refine_burst(_burst(seen), SIZE, SIZE, RefineConfig(min_burst_to_drop=6))
    assert len(kept[3].boxes) == 2
    two = refine_burst(_burst({1: seen[3]}, frames=2), SIZE, SIZE)  # too short a burst to say
    assert len(two[1].boxes) == 2


def test_a_track_takes_its_mean_score_and_a_rare_one_is_neither_filled_nor_dropped() -> None:
    seen = {f: [(SITTER, s)] for f, s in enumerate([0.9, 0.5, 0.7, 0.3, 0.6])}
    seen[1].append((_walker(1), 0.8))
    seen[2].append((_walker(2), 0.4))  # 2 frames of 5: under the 60 % that fills
    refined = refine_burst(_burst(seen), SIZE, SIZE)
    assert all(r.scores[0] == pytest.approx(0.6) for r in refined)
    assert [len(r.boxes) for r in refined] == [1, 2, 2, 1, 1]
    assert refined[1].scores[1] == pytest.approx(0.6)
    own = refine_burst(_burst(seen), SIZE, SIZE, RefineConfig(rescore=False))
    assert [r.scores[0] for r in own] == pytest.approx([0.9, 0.5, 0.7, 0.3, 0.6])


def test_no_fill_over_a_box_of_its_frame() -> None:
    """Two neighbours (IoU 0.25), then one box between them (IoU 0.47 and 0.61), which the tracker
    gives to one of them: the other's fill would overlap it by more than the teacher's own ONMS
    lets two boxes overlap, so it is not added."""
    upright = np.array([300.0, 650.0, 50.0, 90.0, 0.0])
    right = upright + np.array([30.0, 0.0, 0.0, 0.0, 0.0])
    seen = {f: [(upright, 0.8), (right, 0.8)] for f in range(4)}
    seen[4] = [(upright + np.array([18.0, 0.0, 0.0, 0.0, 0.0]), 0.8)]
    assert len(refine_burst(_burst(seen), SIZE, SIZE)[4].boxes) == 1
    assert len(refine_burst(_burst(seen), SIZE, SIZE, RefineConfig(overlap=0.5))[4].boxes) == 2


def test_frame_times_must_increase() -> None:
    frames = _burst({0: [(SITTER, 0.8)]}, frames=3)
    frames[2] = BurstFrame(frames[2].boxes, frames[2].scores, 0.5)
    with pytest.raises(ValueError, match="times must increase"):
        refine_burst(frames, SIZE, SIZE)
