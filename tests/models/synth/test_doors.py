"""Door lines of a room and the true crossings of people walking through them."""

from __future__ import annotations

import numpy as np

from models.synth.doors import DOOR_LINE_HALF_M, CrossingRecorder, door_lines
from models.synth.room import Room


def _room() -> Room:
    lo, hi = np.array([-3.0, -2.0, 0.0]), np.array([3.0, 2.0, 3.0])
    return Room(lo=lo, hi=hi, ppm=50.0, textures={}, doors=[(-2.6, 0.0), (1.0, 1.6)])  # walls x0 and y1


def test_each_door_gets_a_line_parallel_to_its_wall() -> None:
    a, b = door_lines(_room())
    assert (a.id, a.inward) == ("door0", (1.0, 0.0)) and (b.id, b.inward) == ("door1", (0.0, -1.0))
    assert a.a[0] == a.b[0] == -2.0  # 0.6 m further in than the door point, along the wall
    assert abs(a.b[1] - a.a[1]) == 2 * DOOR_LINE_HALF_M
    assert b.a[1] == b.b[1] == 1.0


def test_crossings_in_and_out_and_going_round_the_line() -> None:
    recorder = CrossingRecorder(door_lines(_room()))
    steps = [
        {1: (-2.6, 0.0), 2: (-2.5, 1.5)},
        {1: (-2.2, 0.0), 2: (-2.2, 1.5)},
        {1: (-1.8, 0.1), 2: (-1.8, 1.5)},  # 1 walks in through door0; 2 passes beyond the line's end
        {1: (-2.3, 0.1)},  # 1 walks out again; 2 has left the view
    ]
    got = [recorder.step(s) for s in steps]
    assert got[0] == [] and got[1] == []
    assert got[2] == [{"line": "door0", "person_id": 1, "direction": "in"}]
    assert got[3] == [{"line": "door0", "person_id": 1, "direction": "out"}]
