"""Confirmation by a track's mean score or travel, with the detector settings of ``tracker_thresholds``:
a static false box that scores low never gets an id; people who score low but walk in do, and so do
people who score high; neighbours and crossing paths keep their ids."""

from __future__ import annotations

import numpy as np
import pytest

from models.track import Tracker, TrackerConfig, tracker_thresholds

SIZE = 608  # the rendered clips' size; confirm_travel is a share of the image radius (304 px)


def _tracker(**kwargs: object) -> Tracker:
    return Tracker(TrackerConfig.for_image(SIZE, SIZE, **{**tracker_thresholds(0.2), **kwargs}))


def _box(x: float, y: float, w: float = 24.0, h: float = 48.0) -> list[float]:
    angle = float(np.degrees(np.arctan2(y - SIZE / 2, x - SIZE / 2)) + 90.0)
    return [x, y, w, h, angle]


def test_thresholds_follow_the_counting_threshold() -> None:
    t = tracker_thresholds(0.2)
    assert t["high_score"] == pytest.approx(0.45) and t["confirm_score"] == pytest.approx(0.45)
    assert t["birth_score"] == pytest.approx(0.3) and t["tentative_score"] == pytest.approx(0.2)
    assert t["low_score"] == pytest.approx(0.2 / 3)
    assert t["low_score"] <= t["tentative_score"] <= t["birth_score"] <= t["high_score"]
    assert t["confirm_travel"] * SIZE / 2 == pytest.approx(20.0, abs=0.5)  # pixels at 608 x 608


def test_a_static_low_score_false_box_never_gets_an_id() -> None:
    # clothes on a chair: the same place every frame (1 px of noise), scores 0.25-0.4 and every
    # tenth frame two in a row at 0.47 (two confident boxes in a row used to confirm a track); it
    # keeps one tentative track whose mean score stays low, so it is never confirmed
    tracker = _tracker()
    tracker.update(np.zeros((0, 5)), np.zeros(0))  # not the first frame (whose boxes confirm at once)
    rng = np.random.default_rng(1)
    for f in range(200):
        box = np.array([_box(420 + rng.normal(0, 1), 200 + rng.normal(0, 1))])
        score = np.array([0.47 if f % 10 in (5, 6) else rng.uniform(0.25, 0.4)])
        result = tracker.update(box, score)
        assert result.track_ids.tolist() == [0] and result.tracks == []
    assert len(tracker.tracks) == 1 and not tracker.tracks[0].confirmed


def test_a_person_who_scores_low_gets_an_id_by_walking_in() -> None:
    # scores 0.3-0.4 (never above the confirm score): the id comes once the track has moved
    # confirm_travel (20 px) from where it started, walking 4 px a frame
    tracker = _tracker()
    ids = []
    for f in range(20):
        result = tracker.update(np.array([_box(150 + 4 * f, 300)]), np.array([0.3 + 0.1 * (f % 2)]))
        ids.append(int(result.track_ids[0]))
    first = next(i for i, tid in enumerate(ids) if tid)
    assert 4 <= first <= 7  # 5-6 frames to travel 20 px
    assert set(ids[first:]) == {1}


def test_a_seated_person_who_scores_high_gets_an_id_at_once() -> None:
    tracker = _tracker()
    tracker.update(np.zeros((0, 5)), np.zeros(0))  # not the first frame
    ids = [int(tracker.update(np.array([_box(300, 420)]), np.array([0.6])).track_ids[0]) for _ in range(5)]
    assert ids == [0, 1, 1, 1, 1]  # confirm_hits (2) matches and a mean score above 0.45


def test_mean_score_not_one_box_decides() -> None:
    # a confident first pair confirms; one confident box among doubtful ones does not
    tracker = _tracker()
    tracker.update(np.zeros((0, 5)), np.zeros(0))
    scores = [0.9, 0.25, 0.25, 0.25, 0.25, 0.25]
    ids = [int(tracker.update(np.array([_box(300, 420)]), np.array([s])).track_ids[0]) for s in scores]
    assert ids[:2] == [0, 1]  # two boxes averaging 0.575: confirmed
    tracker = _tracker()
    tracker.update(np.zeros((0, 5)), np.zeros(0))
    scores = [0.32, 0.25, 0.6, 0.25, 0.25, 0.25]
    ids = [int(tracker.update(np.array([_box(300, 420)]), np.array([s])).track_ids[0]) for s in scores]
    assert ids == [0] * 6  # its mean peaks at 0.39, under 0.45


def test_ids_survive_crossing_paths_with_detector_settings() -> None:
    # two people walking towards each other 14 px apart (they pass shoulder to shoulder)
    tracker = _tracker()
    rng = np.random.default_rng(2)
    seen: dict[int, set[int]] = {1: set(), 2: set()}
    for f in range(40):
        a = _box(150 + 7 * f, 250 + rng.normal(0, 1))
        b = _box(430 - 7 * f, 264 + rng.normal(0, 1))
        result = tracker.update(np.array([a, b]), rng.uniform(0.35, 0.7, 2))
        for person, tid in zip((1, 2), result.track_ids.tolist(), strict=True):
            if tid:
                seen[person].add(tid)
    assert len(seen[1]) == 1 and len(seen[2]) == 1 and seen[1] != seen[2]


def test_neighbours_sitting_side_by_side_keep_their_ids() -> None:
    # two seated people 14 px apart, 2 px of jitter, scores around the confirm score
    tracker = _tracker()
    rng = np.random.default_rng(3)
    seen: dict[int, set[int]] = {1: set(), 2: set()}
    for _ in range(150):
        a = _box(380 + rng.normal(0, 2), 380 + rng.normal(0, 2))
        b = _box(394 + rng.normal(0, 2), 380 + rng.normal(0, 2))
        result = tracker.update(np.array([a, b]), rng.uniform(0.45, 0.8, 2))
        for person, tid in zip((1, 2), result.track_ids.tolist(), strict=True):
            if tid:
                seen[person].add(tid)
    assert seen == {1: {1}, 2: {2}}


def test_a_track_lost_heading_out_at_the_rim_is_not_handed_to_the_next_person() -> None:
    # one person walks out through a door at the rim; two frames later the next comes in there
    tracker = _tracker()
    for f in range(8):
        result = tracker.update(np.array([_box(150 - 4 * f, 304)]), np.array([0.7]))  # out to the left
    assert result.track_ids.tolist() == [1]
    for _ in range(2):
        tracker.update(np.zeros((0, 5)), np.zeros(0))
    ids = [
        int(tracker.update(np.array([_box(122 + 4 * f, 304)]), np.array([0.7])).track_ids[0])
        for f in range(3)
    ]
    assert ids == [0, 2, 2]  # a new person, a new id


def test_a_still_person_missed_at_the_rim_keeps_the_id() -> None:
    # someone seated at the rim, missed by the detector for three frames: not heading out, so the
    # track waits rim_max_lost (5) frames for them
    tracker = _tracker()
    for _ in range(10):
        tracker.update(np.array([_box(100, 304)]), np.array([0.7]))
    for _ in range(3):
        assert [t.track_id for t in tracker.update(np.zeros((0, 5)), np.zeros(0)).lost] == [1]
    assert tracker.update(np.array([_box(101, 304)]), np.array([0.7])).track_ids.tolist() == [1]


def test_first_frame_boxes_are_confirmed_at_once_only_from_the_confirm_score() -> None:
    # at start-up a person (0.6) is there and so are clothes on a chair (0.35): the person's box
    # gets its id at once, the chair's waits for the mean score or travel, which it never reaches
    tracker = _tracker()
    boxes = np.array([_box(300, 420), _box(420, 200)])
    ids = [tracker.update(boxes, np.array([0.6, 0.35])).track_ids.tolist() for _ in range(20)]
    assert ids[0] == [1, 0] and all(i == [1, 0] for i in ids)
    # the motion-only defaults (confirm score 0) confirm every first-frame box, as before
    plain = Tracker(TrackerConfig.for_image(SIZE, SIZE))
    assert plain.update(boxes, np.array([0.7, 0.65])).track_ids.tolist() == [1, 2]
