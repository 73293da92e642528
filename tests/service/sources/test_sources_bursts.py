"""``service.cli.bursts``: bursts of consecutive frames from an image folder and from a live camera
(the real GStreamer RTSP test camera, ``tests/support/rtsp_camera.py``), as ``occupancy label
--burst`` takes them."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import daemon_media as dm
import numpy as np
import pytest
from rtsp_camera import RtspCamera

from service.cli.bursts import iter_bursts
from service.cli.frames import check_inputs
from service.errors import UsageError


def test_a_folder_gives_bursts_every_nth_image_in_natural_order(tmp_path: Path) -> None:
    for k in range(11):
        cv2.imwrite(str(tmp_path / f"f_{k}.png"), np.full((8, 8, 3), k, np.uint8))
    bursts = list(iter_bursts(check_inputs([str(tmp_path)]), burst=3, every=5, count=1, interval_s=0.0))
    assert [[name for name, _, _ in b] for b in bursts] == [
        ["f_0", "f_1", "f_2"],
        ["f_5", "f_6", "f_7"],
        ["f_10"],  # the last burst is cut short by the end of the folder
    ]
    assert [t for _, _, t in bursts[1]] == [5.0, 6.0, 7.0]
    assert int(bursts[1][2][1][0, 0, 0]) == 7  # the images are the named files


@pytest.fixture(scope="module")
def camera() -> Iterator[RtspCamera]:
    if not RtspCamera.available():
        pytest.skip("GStreamer RTSP server (gi) is not installed")
    with RtspCamera(dm.free_port(), size=(160, 120), fps=10) as cam:
        yield cam


@pytest.mark.rtsp
def test_a_camera_gives_count_bursts_of_consecutive_frames_apart(camera: RtspCamera) -> None:
    stamps: list[float] = []
    bursts = []
    for b in iter_bursts(check_inputs([camera.url]), burst=3, every=3, count=2, interval_s=1.0):
        stamps.append(time.monotonic())
        bursts.append(b)
    assert [[name for name, _, _ in b] for b in bursts] == [
        ["capture_000000", "capture_000001", "capture_000002"],
        ["capture_000003", "capture_000004", "capture_000005"],
    ]
    assert all(image.shape == (120, 160, 3) for b in bursts for _, image, _ in b)
    assert stamps[1] - stamps[0] >= 1.0  # the pause between bursts: a lower bound a busy machine keeps


@pytest.mark.rtsp
def test_a_camera_nobody_serves_is_a_usage_error_naming_it() -> None:
    url = f"rtsp://127.0.0.1:{dm.free_port()}/cam"  # nobody listens
    with pytest.raises(UsageError, match=re.escape(url)):
        next(iter_bursts(check_inputs([url]), burst=2, every=2, count=1, interval_s=0.0))
