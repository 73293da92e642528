"""The tracker on hand-made scenes: crossing paths, a person hidden for a few frames, a false box."""

from __future__ import annotations

import numpy as np
import pytest

from models.track import FisheyeMotion, Tracker, TrackerConfig

SIZE = 1024


def _tracker(**kwargs: object) -> Tracker:
    return Tracker(TrackerConfig.for_image(SIZE, SIZE, **kwargs))


def _box(x: float, y: float, w: float = 40.0, h: float = 90.0) -> list[float]:
    angle = float(np.degrees(np.arctan2(y - SIZE / 2, x - SIZE / 2)) + 90.0)
    return [x, y, w, h, angle]


def _ids_by_person(
    frames: list[tuple[list[list[float]], list[int]]], tracker: Tracker
) -> dict[int, list[int]]:
    """Run ``tracker`` on frames of (boxes, person ids); -> person id -> the track id of each frame."""
    out: dict[int, list[int]] = {}
    for boxes, people in frames:
        result = tracker.update(np.array(boxes).reshape(-1, 5), np.full(len(boxes), 0.9))
        for pid, tid in zip(people, result.track_ids.tolist(), strict=True):
            out.setdefault(pid, []).append(tid)
    return out


def test_crossing_paths_keep_their_ids() -> None:
    # two people walk towards each other along a line off the centre and pass within 20 px
    frames = []
    for f in range(40):
        a = (200 + 15 * f, 300.0)
        b = (800 - 15 * f, 320.0)
        frames.append(([_box(*a), _box(*b)], [1, 2]))
    ids = _ids_by_person(frames, _tracker())
    assert len(set(ids[1])) == 1 and len(set(ids[2])) == 1, ids
    assert ids[1][0] != ids[2][0]
    assert 0 not in ids[1] + ids[2]


def test_crossing_paths_through_the_centre() -> None:
    # the fisheye worst case: fast through the centre, boxes turning with the polar angle
    frames = []
    for f in range(30):
        t = -1 + f / 14.5
        a = (SIZE / 2 + 300 * t, SIZE / 2 + 10)
        b = (SIZE / 2 + 40, SIZE / 2 - 20 + 300 * t)  # at the crossing 30 px apart, boxes overlapping
        frames.append(([_box(*a), _box(*b)], [1, 2]))
    ids = _ids_by_person(frames, _tracker())
    assert len(set(ids[1])) == 1 and len(set(ids[2])) == 1, ids


def test_person_hidden_for_a_few_frames_keeps_the_id() -> None:
    tracker = _tracker(max_lost=10)
    seen = []
    for f in range(30):
        x, y = 350 + 8 * f, 400 + 3 * f  # inside the image, away from the rim
        hidden = 10 <= f < 16  # six frames behind a pillar
        other = _box(800, 800)
        boxes = [other] if hidden else [_box(x, y), other]
        result = tracker.update(np.array(boxes), np.full(len(boxes), 0.9))
        if not hidden:
            seen.append(int(result.track_ids[0]))
        else:
            assert [t.track_id for t in result.lost] == [seen[0]]
    assert set(seen) == {seen[0]} and seen[0] > 0


def test_a_lost_track_is_dropped_after_max_lost() -> None:
    tracker = _tracker(max_lost=3)
    for f in range(5):
        tracker.update(np.array([_box(300 + 5 * f, 300)]), np.array([0.9]))
    for _ in range(4):
        result = tracker.update(np.zeros((0, 5)), np.zeros(0))
    assert result.lost == [] and tracker.tracks == []
    result = tracker.update(np.array([_box(325, 300)]), np.array([0.9]))
    assert result.track_ids.tolist() == [0]  # a new, tentative track
    result = tracker.update(np.array([_box(330, 300)]), np.array([0.9]))
    assert result.track_ids.tolist() == [2]


def test_a_one_frame_false_box_gets_no_id_and_no_track() -> None:
    tracker = _tracker()
    for f in range(20):
        boxes = [_box(300 + 4 * f, 400)]
        if f == 8:
            boxes.append(_box(700, 700))  # a false detection, one frame only
        result = tracker.update(np.array(boxes), np.full(len(boxes), 0.9))
        if f == 8:
            assert result.track_ids[1] == 0
    assert [t.track_id for t in tracker.tracks] == [1]


def test_low_score_boxes_extend_tracks_but_never_start_them() -> None:
    tracker = _tracker()
    ids = []
    for f in range(12):
        score = 0.9 if f < 4 else 0.3  # the person becomes hard to see (partly hidden)
        result = tracker.update(np.array([_box(300 + 6 * f, 500), _box(700, 300 + 7 * f)]),
                                np.array([score, 0.3]))  # fmt: skip
        ids.append(result.track_ids.tolist())
    assert all(row[0] == 1 for row in ids)
    assert all(row[1] == 0 for row in ids)  # the always-low box never becomes a track


def test_ids_count_from_one_without_gaps_and_first_frame_confirms() -> None:
    tracker = _tracker()
    result = tracker.update(np.array([_box(200, 200), _box(600, 600)]), np.array([0.9, 0.8]))
    assert sorted(result.track_ids.tolist()) == [1, 2]
    result = tracker.update(
        np.array([_box(202, 200), _box(602, 600), _box(400, 800)]), np.array([0.9, 0.8, 0.9])
    )
    assert result.track_ids.tolist() == [1, 2, 0]  # the newcomer is tentative
    result = tracker.update(
        np.array([_box(204, 200), _box(604, 600), _box(401, 800)]), np.array([0.9, 0.8, 0.9])
    )
    assert result.track_ids.tolist() == [1, 2, 3]
    assert result.ids.tolist() == [1, 2, 3] and result.boxes.shape == (3, 5)


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="boxes but"):
        _tracker().update(np.zeros((2, 5)), np.zeros(3))
    with pytest.raises(ValueError, match="low_score"):
        TrackerConfig(low_score=0.8, high_score=0.5)


def test_motion_noise_is_larger_at_the_centre_than_at_the_rim() -> None:
    motion = FisheyeMotion(centre=(500.0, 500.0), radius=500.0)
    scale = motion.scale(np.array([[500.0, 500.0], [500.0, 990.0]]))
    assert scale[0] == pytest.approx(1.0) and scale[1] < 0.5
    mean, cov = motion.initiate(np.array([[500.0, 500.0], [500.0, 990.0]]))
    _, pred = motion.predict(mean, cov)
    assert pred[0, 0, 0] > pred[1, 0, 0]


def test_a_track_lost_at_the_rim_is_dropped_sooner() -> None:
    # someone leaves by a door at the rim; the next person coming in there must get a new id
    tracker = _tracker(max_lost=30, rim_max_lost=3)
    for f in range(6):
        tracker.update(np.array([_box(100 - 5 * f, 512)]), np.array([0.9]))  # walks out at the left rim
    for _ in range(4):
        tracker.update(np.zeros((0, 5)), np.zeros(0))
    assert tracker.tracks == []
    tracker.update(np.array([_box(80, 512)]), np.array([0.9]))
    result = tracker.update(np.array([_box(85, 512)]), np.array([0.9]))
    assert result.track_ids.tolist() == [2]
