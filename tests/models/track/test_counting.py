"""Door lines (both directions, jitter on the line, going round its end) and zones (count, dwell)."""

from __future__ import annotations

import numpy as np
import pytest

from models.track import Line, LineCounter, Zone, ZoneCounter

DOOR = Line("door", (100.0, 200.0), (300.0, 200.0), in_side="right")  # looking +x on screen: y > 200 is in


def _walk(counter: LineCounter, ys: list[float], x: float = 200.0, tid: int = 1) -> list[str]:
    out: list[str] = []
    for y in ys:
        out += [c.direction for c in counter.update(np.array([tid]), np.array([[x, y]]))]
    return out


def test_in_side_follows_the_screen() -> None:
    d = DOOR.signed_distance(np.array([[200.0, 250.0], [200.0, 150.0]]))
    assert d[0] == pytest.approx(50.0) and d[1] == pytest.approx(-50.0)
    left = Line("l", (100.0, 200.0), (300.0, 200.0), in_side="left")
    assert left.signed_distance(np.array([[200.0, 250.0]]))[0] == pytest.approx(-50.0)


def test_crossing_in_then_out() -> None:
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [150, 170, 190, 210, 230, 250]) == ["in"]
    assert _walk(counter, [230, 210, 190, 170]) == ["out"]
    assert (counter.total_in, counter.total_out) == (1, 1)


def test_jitter_on_the_line_never_counts_twice() -> None:
    counter = LineCounter(DOOR, hysteresis=5.0)
    rng = np.random.default_rng(0)
    ys = [150.0, 180.0, *(200 + rng.uniform(-4.5, 4.5, 50)), 230.0, 260.0]
    # the centre wanders back and forth over the line inside the dead band, then goes in
    assert _walk(counter, ys) == ["in"]
    # standing just inside with jitter larger than the band on the in side only: no more counts
    assert _walk(counter, list(212 + rng.uniform(-6, 6, 40))) == []
    assert (counter.total_in, counter.total_out) == (1, 0)


def test_jitter_straddling_the_band_counts_each_real_pass_once() -> None:
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [180, 196, 203, 197, 204, 198, 206, 220]) == ["in"]


def test_min_frames_ignores_a_one_frame_jump_over_the_band() -> None:
    counter = LineCounter(DOOR, hysteresis=5.0, min_frames=2)
    assert _walk(counter, [180, 190, 215, 190, 185]) == []  # one frame on the in side: no count
    assert _walk(counter, [215, 220]) == ["in"]  # two frames: counted once
    assert (counter.total_in, counter.total_out) == (1, 0)


def test_going_round_the_end_of_the_line_does_not_count() -> None:
    counter = LineCounter(DOOR, hysteresis=5.0)
    path = [(50.0, 150.0), (50.0, 200.0), (50.0, 250.0)]  # left of the segment's first point
    out = []
    for p in path:
        out += counter.update(np.array([1]), np.array([p]))
    assert out == [] and counter.total_in == 0


def test_a_track_hidden_while_crossing_counts_when_seen_again() -> None:
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [150, 170]) == []
    for _ in range(5):
        assert counter.update(np.zeros(0, dtype=np.int64), np.zeros((0, 2))) == []
    assert _walk(counter, [240]) == ["in"]


def test_two_people_at_once_and_crossing_records() -> None:
    counter = LineCounter(DOOR, hysteresis=5.0)
    counter.update(np.array([1, 2]), np.array([[150.0, 150.0], [250.0, 260.0]]))
    crossings = counter.update(np.array([1, 2]), np.array([[150.0, 250.0], [250.0, 150.0]]), time_s=1.5)
    assert sorted((c.track_id, c.direction) for c in crossings) == [(1, "in"), (2, "out")]
    assert all(c.time_s == 1.5 and c.frame == 1 and c.line == "door" for c in crossings)


def test_zero_length_line_is_refused() -> None:
    with pytest.raises(ValueError, match="zero length"):
        Line("x", (5.0, 5.0), (5.0, 5.0))


def test_zone_count_and_dwell() -> None:
    zone = ZoneCounter(Zone("desk", polygon=((0, 0), (100, 0), (100, 100), (0, 100))), exit_after_s=1.0)
    state, ended = zone.update(np.array([1, 2]), np.array([[50.0, 50.0], [150.0, 50.0]]), time_s=0.0)
    assert state.count == 1 and state.track_ids == (1,) and state.dwell_s == (0.0,)
    state, _ = zone.update(np.array([1, 2]), np.array([[50.0, 50.0], [60.0, 50.0]]), time_s=2.0)
    assert state.count == 2 and state.dwell_s == (2.0, 0.0)
    assert state.mean_dwell_s == pytest.approx(1.0) and state.max_dwell_s == pytest.approx(2.0)
    state, ended = zone.update(np.array([1, 2]), np.array([[50.0, 50.0], [160.0, 50.0]]), time_s=5.0)
    assert state.count == 1 and [(v.track_id, v.duration_s) for v in ended] == [(2, 0.0)]
    # track 1 disappears: still inside within exit_after_s, then its visit ends at the last sighting
    state, ended = zone.update(np.zeros(0), np.zeros((0, 2)), time_s=5.5)
    assert state.count == 1 and ended == []
    state, ended = zone.update(np.zeros(0), np.zeros((0, 2)), time_s=6.5)
    assert state.count == 0 and [(v.track_id, v.enter_s, v.exit_s) for v in ended] == [(1, 0.0, 5.0)]
    assert [v.duration_s for v in zone.visits] == [0.0, 5.0]


def test_circle_zone_and_bad_zones() -> None:
    zone = Zone("c", circle=(100.0, 100.0, 50.0))
    assert zone.contains(np.array([[100.0, 140.0], [100.0, 160.0]])).tolist() == [True, False]
    with pytest.raises(ValueError, match="exactly one"):
        Zone("z")
    with pytest.raises(ValueError, match="3 points"):
        Zone("z", polygon=((0.0, 0.0), (1.0, 1.0)))


def test_a_path_just_beyond_the_end_counts_within_the_margin() -> None:
    # a box centre passes 10 px beyond the end of a 200 px door line (someone close to the jamb)
    counter = LineCounter(DOOR, hysteresis=5.0)  # end_margin 0.1: 20 px either end
    assert _walk(counter, [170, 190, 210, 230], x=310.0) == ["in"]
    strict = LineCounter(DOOR, hysteresis=5.0, end_margin=0.0)
    assert _walk(strict, [170, 190, 210, 230], x=310.0) == []
    assert _walk(LineCounter(DOOR, hysteresis=5.0), [170, 190, 210, 230], x=330.0) == []  # 30 px out


def test_a_person_dithering_on_the_line_counts_at_most_one_net_crossing() -> None:
    # someone stops on the door line; their box centre swings with their posture, now and then a
    # single frame beyond the dead band on the other side: with min_frames 2 it counts only the
    # one real entry
    counter = LineCounter(DOOR, hysteresis=5.0, min_frames=2)
    rng = np.random.default_rng(4)
    ys = [150.0, 170.0, 190.0]
    for k in range(60):
        ys.append(200 + rng.uniform(-4.5, 4.5) if k % 9 else (194.0 if k % 18 else 207.0))
    assert _walk(counter, ys) == []  # not settled on the in side for two frames: no count
    assert _walk(counter, [210, 225, 240, 203, 197, 209, 230]) == ["in"]
    assert (counter.total_in, counter.total_out) == (1, 0)


def test_crossing_report_uses_the_end_margin() -> None:
    from models.track.evaluate import FrameTracks
    from models.track.files import crossing_report

    doc = {
        "images": [{"width": 400}],
        "lines": [{"id": "door", "points": [[100, 200], [300, 200]], "in_side": "right"}],
        "crossings": [{"line": "door", "person_id": 1, "direction": "in", "frame": 2}],
    }
    # the track's centre passes 10 px beyond the line's end at (300, 200)
    dt: list[FrameTracks] = [([1], np.array([[310.0, y, 20.0, 40.0, 0.0]])) for y in (170, 190, 210, 230)]
    report = crossing_report(doc, dt)
    assert (report.found, report.extra) == (1, 0)
    assert crossing_report(doc, dt, end_margin=0.0).found == 0


def _gone(counter: LineCounter, frames: int) -> list[str]:
    """``frames`` updates with no track in view."""
    out: list[str] = []
    for _ in range(frames):
        out += [c.direction for c in counter.update(np.zeros(0, dtype=np.int64), np.zeros((0, 2)))]
    return out


def test_a_track_last_seen_just_past_the_line_counts_once_it_is_gone() -> None:
    # someone walks out of a door and is last boxed 2 px past the line, inside the 5 px dead band
    counter = LineCounter(DOOR, hysteresis=5.0)  # vanish_after 3
    assert _walk(counter, [240, 225, 210, 203, 198]) == []
    assert _gone(counter, 2) == []  # missed for two updates: may still come back
    crossings = counter.update(np.zeros(0, dtype=np.int64), np.zeros((0, 2)))
    assert [(c.track_id, c.direction, c.frame) for c in crossings] == [(1, "out", 7)]
    assert _gone(counter, 10) == [] and (counter.total_in, counter.total_out) == (0, 1)
    # off: the same walk never counts
    off = LineCounter(DOOR, hysteresis=5.0, vanish_after=0)
    assert _walk(off, [240, 225, 210, 203, 198]) == [] and _gone(off, 10) == []


def test_a_track_that_stops_on_its_own_side_of_the_line_or_comes_back_does_not_count() -> None:
    # last seen in the dead band but on the side it came from: no crossing
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [240, 220, 203]) == [] and _gone(counter, 10) == []
    # just past the line, missed for two updates, then seen again walking back in: no crossing
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [240, 220, 198]) == [] and _gone(counter, 2) == []
    assert _walk(counter, [215, 240]) == [] and _gone(counter, 10) == []
    assert (counter.total_in, counter.total_out) == (0, 0)


def test_a_track_counted_when_gone_that_comes_back_in_counts_in_again() -> None:
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [240, 220, 198]) == [] and _gone(counter, 3) == ["out"]
    assert _walk(counter, [199, 215, 240]) == ["in"]  # the same id walks back in: a new crossing
    assert (counter.total_in, counter.total_out) == (1, 1)


def test_a_track_first_seen_on_the_line_counts_when_it_settles_on_the_other_side() -> None:
    # someone comes in through a door and is first boxed 3 px outside the line, in the dead band
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [197, 201, 206, 220]) == ["in"]
    # first seen in the band on the in side, then walks in: it never was outside, no crossing
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [203, 210, 230]) == []
    # first seen in the band outside, then walks away outside: no crossing
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [197, 190, 170]) == []
    # first seen in the band outside but beyond the end of the line (margin included): no crossing
    counter = LineCounter(DOOR, hysteresis=5.0)
    assert _walk(counter, [197, 206, 220], x=340.0) == []
