"""MOT metrics through motmetrics: perfect tracks, an identity switch, misses and a false track."""

from __future__ import annotations

import numpy as np
import pytest

from models.track import Tracker, TrackerConfig, mot_metrics


def _frames(n: int) -> list[tuple[list[int], np.ndarray]]:
    out = []
    for f in range(n):
        boxes = np.array([[100 + 5 * f, 100, 40, 80, 0], [400, 100 + 5 * f, 40, 80, 90]], dtype=float)
        out.append(([1, 2], boxes))
    return out


def test_perfect_tracks() -> None:
    gt = _frames(10)
    dt = [([7, 9], b) for _, b in gt]  # ids need not be the same numbers
    m = mot_metrics(gt, dt)
    assert m.mota == pytest.approx(1.0) and m.idf1 == pytest.approx(1.0) and m.id_switches == 0
    assert m.objects == 20 and m.frames == 10


def test_identity_switch_lowers_idf1_and_counts() -> None:
    gt = _frames(10)
    dt = [([7, 9] if f < 5 else [9, 7], b) for f, (_, b) in enumerate(gt)]
    # the boxes are far apart, so the swap is an id switch for both people
    m = mot_metrics(gt, dt)
    assert m.id_switches == 2
    assert m.idf1 == pytest.approx(0.5)
    assert m.mota == pytest.approx(1.0 - 2 / 20)


def test_misses_and_false_positives_by_rotated_iou() -> None:
    gt = _frames(4)
    dt = []
    for f, (_, b) in enumerate(gt):
        moved = b.copy()
        moved[1, 4] += 90.0 if f == 0 else 0.0  # turned by 90 degrees: IoU < 0.5, a miss and a false box
        dt.append(([1, 2], moved) if f != 3 else ([1], moved[:1]))
    m = mot_metrics(gt, dt)
    assert m.misses == 2 and m.false_positives == 1


def test_frame_mappings_and_missing_frames() -> None:
    gt = {f"frame_{f:06d}": v for f, v in enumerate(_frames(3))}
    dt = {"frame_000000": gt["frame_000000"], "frame_000002": gt["frame_000002"]}
    m = mot_metrics(gt, dt)
    assert m.misses == 2 and m.frames == 3


def test_tracker_on_jittered_truth_reaches_high_idf1() -> None:
    rng = np.random.default_rng(1)
    gt = _frames(60)
    tracker = Tracker(TrackerConfig.for_image(608, 608))
    dt = []
    for _ids, boxes in gt:
        noisy = boxes + np.c_[rng.normal(0, 2, (2, 2)), np.zeros((2, 3))]
        result = tracker.update(noisy, np.full(2, 0.9))
        keep = result.track_ids > 0
        dt.append((result.track_ids[keep].tolist(), noisy[keep]))
    m = mot_metrics(gt, dt)
    assert m.idf1 > 0.95 and m.id_switches == 0
