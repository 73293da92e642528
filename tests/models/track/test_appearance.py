"""The colour descriptor of person boxes and the tracker's appearance cue on hand-made scenes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from models.track import Tracker, TrackerConfig, box_colours, colour_distance

SIZE = 1024
RED, BLUE, GREEN, YELLOW = (40, 40, 200), (200, 120, 30), (40, 180, 40), (30, 200, 220)  # BGR


def _box(x: float, y: float, w: float = 40.0, h: float = 90.0) -> list[float]:
    angle = float(np.degrees(np.arctan2(y - SIZE / 2, x - SIZE / 2)) + 90.0)
    return [x, y, w, h, angle]


def _paint(
    boxes: list[list[float]], colours: list[tuple[tuple[int, int, int], tuple[int, int, int]]]
) -> np.ndarray:
    """A grey frame with each box filled in two colours: the half nearer the image centre, the other."""
    image = np.full((SIZE, SIZE, 3), 128, np.uint8)
    for (cx, cy, w, h, a), (inner, outer) in zip(boxes, colours, strict=True):
        rad = np.radians(a)
        hx, hy = -np.sin(rad), np.cos(rad)
        if (cx - SIZE / 2) * hx + (cy - SIZE / 2) * hy < 0:
            hx, hy = -hx, -hy  # the h axis pointing away from the centre
        for sign, colour in ((-1, inner), (1, outer)):
            centre = (cx + sign * hx * h / 4, cy + sign * hy * h / 4)
            pts = cv2.boxPoints((centre, (w, h / 2), a)).astype(np.int32)
            cv2.fillPoly(image, [pts], colour)
    return image


def test_descriptor_shape_and_range() -> None:
    boxes = [_box(300, 400), _box(700, 600)]
    d = box_colours(_paint(boxes, [(RED, BLUE), (GREEN, YELLOW)]), np.array(boxes))
    assert d.shape == (2, 6) and d.dtype == np.float32
    assert np.all(d >= 0) and np.all(d <= 1)
    assert box_colours(np.zeros((64, 64, 3), np.uint8), np.zeros((0, 5))).shape == (0, 6)
    assert box_colours(np.zeros((64, 64, 3), np.uint8), np.zeros((0, 5)), bands=3).shape == (0, 9)


def test_a_colour_change_changes_the_descriptor() -> None:
    boxes = [_box(300, 400)]
    same = box_colours(_paint(boxes, [(RED, BLUE)]), np.array(boxes))
    again = box_colours(_paint(boxes, [(RED, BLUE)]), np.array(boxes))
    other_shirt = box_colours(_paint(boxes, [(RED, GREEN)]), np.array(boxes))
    swapped = box_colours(_paint(boxes, [(BLUE, RED)]), np.array(boxes))  # the halves matter
    assert colour_distance(same, again)[0, 0] == 0.0
    assert colour_distance(same, other_shirt)[0, 0] > 0.05
    assert colour_distance(same, swapped)[0, 0] > 0.05


def test_turning_the_frame_with_the_box_keeps_the_descriptor() -> None:
    box = _box(330, 420)
    image = _paint([box], [(RED, BLUE)])
    d = box_colours(image, np.array([box]))
    # the frame turned 90 degrees counter-clockwise: (x, y) -> (y, W - 1 - x), the box 90 degrees less
    turned = np.ascontiguousarray(np.rot90(image))
    x, y, w, h, a = box
    d_turned = box_colours(turned, np.array([[y, SIZE - 1 - x, w, h, a - 90.0]]))
    # and the detector's other way round for the same box (a + 180): the slices still go outwards
    d_flipped = box_colours(image, np.array([[x, y, w, h, a + 180.0]]))
    # a free rotation (not a multiple of 90: resampled pixels)
    m = cv2.getRotationMatrix2D((SIZE / 2, SIZE / 2), -37.0, 1.0)  # 37 degrees clockwise
    free = cv2.warpAffine(image, m, (SIZE, SIZE), borderValue=(128, 128, 128))
    fx, fy = m @ np.array([x, y, 1.0])
    d_free = box_colours(free, np.array([[fx, fy, w, h, a + 37.0]]))
    assert colour_distance(d, d_turned)[0, 0] < 0.005
    assert colour_distance(d, d_flipped)[0, 0] < 0.005
    assert colour_distance(d, d_free)[0, 0] < 0.01


def test_boxes_partly_outside_the_frame() -> None:
    box = [[5.0, 500.0, 40.0, 90.0, 0.0], [-500.0, -500.0, 40.0, 90.0, 0.0]]
    d = box_colours(np.full((SIZE, SIZE, 3), 128, np.uint8), np.array(box))
    assert np.all(np.isfinite(d)) and d.shape == (2, 6)
    assert np.all(d[1] == 0.0)  # nothing of it in the frame


def _bounce(descriptors: bool) -> dict[int, set[int]]:
    """Two people walk towards each other, are both hidden for 4 frames where they meet and turn
    back there: a constant-velocity tracker predicts each on the other's side."""
    tracker = Tracker(TrackerConfig.for_image(SIZE, SIZE))
    ids: dict[int, set[int]] = {1: set(), 2: set()}
    speed, meet = 8, 18
    for f in range(2 * meet + 10):
        t = f if f <= meet else 2 * meet - f
        boxes = [] if meet - 2 <= f < meet + 2 else [_box(300 + speed * t, 400), _box(600 - speed * t, 400)]
        image = _paint(boxes, [(RED, BLUE), (GREEN, YELLOW)][: len(boxes)])
        arr = np.array(boxes, dtype=np.float64).reshape(-1, 5)
        desc = box_colours(image, arr) if descriptors else None
        result = tracker.update(arr, np.full(len(boxes), 0.9), desc)
        for person, tid in zip((1, 2), result.track_ids.tolist(), strict=False):
            ids[person].add(tid)
    return ids


def test_people_turning_back_where_they_meet_keep_their_ids_by_colour() -> None:
    motion = _bounce(descriptors=False)
    assert motion[1] == motion[2] == {1, 2}  # motion alone hands each one's id to the other
    colour = _bounce(descriptors=True)
    assert colour == {1: {1}, 2: {2}}


def test_the_next_person_in_does_not_take_a_lost_id() -> None:
    # a person walks up and is missed for 3 frames; another, in other clothes, turns up where the
    # first one was heading (a queue through a door) and walks on
    def run(descriptors: bool) -> tuple[set[int], set[int]]:
        tracker = Tracker(TrackerConfig.for_image(SIZE, SIZE))
        first, second = set(), set()
        for f in range(30):
            if f < 15:
                boxes, people, colours = [_box(300 + 6 * f, 420)], [1], [(RED, BLUE)]
            elif f < 18:
                boxes, people, colours = [], [], []
            else:
                boxes, people, colours = [_box(300 + 6 * f, 420)], [2], [(GREEN, YELLOW)]
            arr = np.array(boxes, dtype=np.float64).reshape(-1, 5)
            desc = box_colours(_paint(boxes, colours), arr) if descriptors else None
            result = tracker.update(arr, np.full(len(boxes), 0.9), desc)
            for person, tid in zip(people, result.track_ids.tolist(), strict=True):
                (first if person == 1 else second).add(tid)
        return first, second

    first, second = run(descriptors=False)
    assert first & second  # motion alone: the second person continues the first one's track
    first, second = run(descriptors=True)
    assert not (first & second - {0}) and first == {1}


def test_appearance_weight_picks_the_box_of_the_same_colours() -> None:
    # one track, then two boxes equally far from it: the colours decide (with a weight in the cost)
    def second_frame_id(weight: float, descriptors: bool) -> int:
        tracker = Tracker(TrackerConfig.for_image(SIZE, SIZE, appearance_weight=weight))
        start = [_box(400, 400)]
        arr = np.array(start)
        tracker.update(
            arr, np.full(1, 0.9), box_colours(_paint(start, [(RED, BLUE)]), arr) if descriptors else None
        )
        boxes = [_box(385, 400), _box(415, 400)]  # the right one in the first person's colours
        arr = np.array(boxes)
        desc = box_colours(_paint(boxes, [(GREEN, YELLOW), (RED, BLUE)]), arr) if descriptors else None
        return int(np.flatnonzero(tracker.update(arr, np.full(2, 0.9), desc).track_ids == 1)[0])

    assert second_frame_id(5.0, descriptors=True) == 1
    assert second_frame_id(0.0, descriptors=False) == 0  # motion only: the first box, as before


def test_descriptors_must_match_the_boxes() -> None:
    tracker = Tracker(TrackerConfig.for_image(SIZE, SIZE))
    with pytest.raises(ValueError, match="descriptors"):
        tracker.update(np.array([_box(300, 300)]), np.array([0.9]), np.zeros((2, 6)))
    # no boxes: any (empty) descriptors are fine
    assert len(tracker.update(np.zeros((0, 5)), np.zeros(0), np.zeros((0, 6))).track_ids) == 0


def test_boxes_overlapping_another_are_not_gated_with_appearance_overlap() -> None:
    # a person missed for a frame comes back half covered by someone else: their box's colours are
    # mixed; with ``appearance_overlap`` such a box is not held to the track's colours
    def ids_of_the_return(overlap: float) -> int:
        tracker = Tracker(TrackerConfig.for_image(SIZE, SIZE, appearance_overlap=overlap))
        own, other = np.full((1, 6), 0.2), np.full((1, 6), 0.6)
        for _ in range(3):
            tracker.update(np.array([_box(300, 400)]), np.full(1, 0.9), own)
        tracker.update(np.zeros((0, 5)), np.zeros(0), np.zeros((0, 6)))  # missed
        boxes = np.array([_box(300, 400), _box(300, 430)])  # the second one covers half of it
        result = tracker.update(boxes, np.array([0.9, 0.3]), np.concatenate([other, other]))
        return int(result.track_ids[0])

    assert ids_of_the_return(1.0) == 0  # gated: a new (tentative) track
    assert ids_of_the_return(0.1) == 1


def test_a_frame_view_and_unequal_slices_give_the_same_colours() -> None:
    # the daemon may pass a view of a larger buffer (not contiguous): the same descriptors as a copy
    boxes = np.array([_box(300, 400), _box(700, 600), _box(1010, 512)])  # the last one partly outside
    image = _paint(boxes.tolist(), [(RED, BLUE), (GREEN, YELLOW), (BLUE, GREEN)])
    wide = np.zeros((SIZE, SIZE + 64, 3), np.uint8)
    wide[:, :SIZE] = image
    view = wide[:, :SIZE]
    assert not view.flags.c_contiguous
    assert np.array_equal(box_colours(view, boxes), box_colours(image, boxes))
    # slices of unequal length (12 points along h in 5 slices): inner ones the inner colour, outer
    # ones the outer colour, in order, as with equal slices
    d = box_colours(image, boxes[:1], bands=5).reshape(5, 3)
    two = box_colours(image, boxes[:1]).reshape(2, 3)
    assert np.allclose(d[0], two[0], atol=0.02) and np.allclose(d[4], two[1], atol=0.02)
    assert colour_distance(d[:1], d[4:])[0, 0] > 0.05
