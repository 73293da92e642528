"""``RateMeter``: frame and detection rates over a window, not an average of ``1 / gap``."""

from __future__ import annotations

import itertools
import time

import pytest

from service.hub import RATE_WINDOW_S, CameraHub, RateMeter
from service.types import CameraInfo


def jittered_12fps(seconds: float) -> list[float]:
    """Arrival times of a file paced at 12 fps on a busy machine: every 5th frame 75 ms late, and
    the frame after it on time again (8 ms after the late one), as the reader's pacing gives."""
    period = 1 / 12
    times = []
    for i in range(round(seconds * 12)):
        t = i * period
        if i % 5 == 3:
            t += 0.075
        times.append(100.0 + t)
    return times


def ewma_of_inverse_gaps(times: list[float]) -> list[float]:
    """What ``fps`` used to be: ``0.9 * fps + 0.1 / gap`` at every frame."""
    fps, out = 0.0, []
    for a, b in itertools.pairwise(times):
        inst = 1.0 / (b - a)
        fps = inst if not fps else 0.9 * fps + 0.1 * inst
        out.append(fps)
    return out


def test_a_12_fps_source_with_late_frames_reads_12_at_every_frame() -> None:
    times = jittered_12fps(12.0)
    assert max(ewma_of_inverse_gaps(times)[24:]) > 20  # the old measure jumped (the issue: 12-25)
    meter = RateMeter()
    rates = []
    for t in times:
        meter.tick(t)
        rates.append(meter.rate(t))
    settled = rates[36:]  # from three seconds on
    assert min(settled) >= 11.5 and max(settled) <= 12.5, (min(settled), max(settled))
    assert meter.events == 144


def test_the_rate_is_the_count_in_the_window_and_falls_to_zero_when_frames_stop() -> None:
    meter = RateMeter(window_s=5.0)
    times = [10.0 + i * 0.125 for i in range(80)]  # 8 fps for 10 s (exact binary fractions)
    for t in times:
        meter.tick(t)
    last = times[-1]
    assert meter.rate(last) == 40 / 5.0  # the frames in (last - 5, last]
    assert meter.rate(last + 2.5) == 20 / 5.0  # half of them have left the window
    assert meter.rate(last + 5.0) == 0.0


def test_before_a_full_window_the_rate_is_frames_over_the_time_they_span() -> None:
    meter = RateMeter(window_s=5.0)
    assert meter.rate(0.0) == 0.0
    meter.tick(0.0)
    assert meter.rate(0.5) == 0.0  # one frame is no rate yet
    for t in (0.25, 0.5, 0.75, 1.0):
        meter.tick(t)
    assert meter.rate(1.0) == pytest.approx(4.0)
    with pytest.raises(ValueError):
        RateMeter(window_s=0)


def test_camera_fps_and_detect_hz_read_their_meters() -> None:
    cam = CameraHub(CameraInfo("cam0", "Cam", "x"))
    assert cam.fps_in == 0.0 and cam.detect_hz == 0.0
    now = time.monotonic()
    for i in range(11):  # 10 frames a second over the last second
        cam.frame_rate.tick(now - 1.0 + i * 0.1)
    for i in range(3):  # 2 passes a second
        cam.detect_rate.tick(now - 1.0 + i * 0.5)
    assert RATE_WINDOW_S > 2.0
    assert cam.fps_in == pytest.approx(10.0, rel=1e-6)
    assert cam.detect_hz == pytest.approx(2.0, rel=1e-6)
