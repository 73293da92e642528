"""``FrameCollector`` with bursts: each frame the adaptation will hold back is taken as a burst of
frames offered one after another, near-duplicates or not: the middle one is the frame, the others are
kept under ``bursts/`` by their offset from it for ``occupancy adapt --bursts``; they move with their
frame into the next round's set and go with it."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))

import cv2
import daemon_media as dm
import numpy as np

from models.train.adapt import held_back
from service.adaptation import FrameCollector


def _names(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*.jpg"))


def test_a_held_back_frame_is_followed_by_its_burst_and_the_set_waits_for_it(tmp_path: Path) -> None:
    assert [i for i in range(8) if held_back(i, 0.2)] == [2, 7]
    collector = FrameCollector(tmp_path / "frames", needed=3, min_change=2.0, burst=3, holdout=0.2)
    assert collector.offer(dm.moving_frame(0, 64, 64)) and collector.offer(dm.moving_frame(9, 64, 64))
    assert not collector.in_burst
    first = dm.moving_frame(18, 64, 64)
    assert collector.offer(first) and collector.in_burst and collector.count == 2  # frame 2: held back
    middle = np.zeros_like(first)
    assert collector.offer(middle)  # a burst takes what follows, near-duplicate or not
    assert collector.in_burst and not collector.full
    assert collector.offer(first.copy())
    assert not collector.in_burst and collector.full and collector.count == 3
    assert not collector.offer(dm.moving_frame(40, 64, 64))
    assert _names(tmp_path / "frames") == [
        "bursts/frame_00002/+1.jpg",
        "bursts/frame_00002/-1.jpg",
        "frame_00000.jpg",
        "frame_00001.jpg",
        "frame_00002.jpg",
    ]
    kept = cv2.imread(str(tmp_path / "frames" / "frame_00002.jpg"))
    assert kept.max() < 10  # the middle frame is the one kept
    files = sum(p.stat().st_size for p in (tmp_path / "frames").rglob("*.jpg"))
    assert collector.bytes == files
    assert FrameCollector(tmp_path / "frames", needed=3, min_change=2.0, burst=3).bytes == files  # a restart


def test_bursts_move_with_their_frames_into_the_next_round_and_go_with_the_set(tmp_path: Path) -> None:
    upcoming = FrameCollector(tmp_path / "next", needed=4, min_change=2.0, burst=2, holdout=0.2)
    for i in range(4):
        assert upcoming.offer(dm.moving_frame(9 * i, 64, 64))
        if upcoming.in_burst:
            assert upcoming.offer(dm.moving_frame(9 * i + 4, 64, 64))
    current = FrameCollector(tmp_path / "frames", needed=4, min_change=2.0, burst=2, holdout=0.2)
    current.take_from(upcoming)
    assert current.count == 4 and upcoming.count == 0
    assert _names(tmp_path / "frames") == [
        "bursts/frame_00002/-1.jpg",
        *(f"frame_{i:05d}.jpg" for i in range(4)),
    ]
    assert _names(tmp_path / "next") == []
    assert current.bytes == sum(p.stat().st_size for p in (tmp_path / "frames").rglob("*.jpg"))
    current.clear()
    assert _names(tmp_path / "frames") == [] and current.bytes == 0 and not current.in_burst


def test_with_burst_all_every_frame_is_taken_as_a_burst(tmp_path: Path) -> None:
    collector = FrameCollector(tmp_path / "frames", needed=2, min_change=2.0, burst=3, burst_all=True)
    for i in range(2):
        assert collector.offer(dm.moving_frame(9 * i, 64, 64)) and collector.in_burst
        assert collector.offer(dm.moving_frame(9 * i + 3, 64, 64))
        assert collector.offer(dm.moving_frame(9 * i + 6, 64, 64)) and not collector.in_burst
    assert collector.full and collector.count == 2
    assert _names(tmp_path / "frames") == [
        "bursts/frame_00000/+1.jpg",
        "bursts/frame_00000/-1.jpg",
        "bursts/frame_00001/+1.jpg",
        "bursts/frame_00001/-1.jpg",
        "frame_00000.jpg",
        "frame_00001.jpg",
    ]
