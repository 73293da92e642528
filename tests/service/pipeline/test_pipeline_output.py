"""The output thread: the number burned into the video is the web pages' number, and the fps cap."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace
from typing import Any

import daemon_media as dm
import numpy as np
from polling import wait_until

from service.config.model import CameraConfig, ModelConfig, VideoConfig
from service.hub import Hub
from service.pipeline import Pipeline
from service.pipeline.annotate import compose, draw, fit
from service.pipeline.annotate_tracks import draw_tracks
from service.pipeline.output import RateCap
from service.sources.frame import Frame
from service.types import CameraInfo, CountSnapshot, people_count

STAMP = 1_700_000_000.0


class ScriptedDetector:
    """Returns ``schedule[i]`` boxes on pass ``i``; past the schedule it blocks until ``release``."""

    conf_threshold = 0.5  # the boxes score 0.9 whatever the floor

    def __init__(self, schedule: list[int]) -> None:
        self.schedule = schedule
        self.calls = 0
        self.release = threading.Event()

    def detect_batch(self, frames: list[np.ndarray]) -> list[Any]:
        call, self.calls = self.calls, self.calls + 1
        if call >= len(self.schedule):
            self.release.wait(30)
        n = self.schedule[min(call, len(self.schedule) - 1)]
        boxes = np.array([[60 + 50 * k, 100, 24, 60, 0] for k in range(n)], np.float32).reshape(-1, 5)
        return [SimpleNamespace(boxes=boxes, scores=np.full(n, 0.9, np.float32)) for _ in frames]


def wait_for(predicate: Any, timeout: float = 20.0) -> bool:
    return bool(wait_until(predicate, timeout, 0.02))


def test_the_video_label_is_the_smoothed_count_rounded_with_the_raw_count_beside_it() -> None:
    hub = Hub([CameraInfo("a", "Hall", "x")])
    cam = hub.get("a")
    assert cam is not None
    counts: list[CountSnapshot] = []
    cam.counts.subscribe(counts.append)
    detector = ScriptedDetector([4, 4, 1])  # the third pass: raw 1, median of (4, 4, 1) = 4
    video = VideoConfig(max_side=160, gop=5)
    camera = CameraConfig(id="a", source="x", name="Hall")
    model = ModelConfig(smoothing_window=3, max_carry_s=0)  # one still picture: each frame detected
    pipeline = Pipeline([camera], hub, detector, model, video)
    image = dm.moving_frame(0, 320, 320)

    def put(index: int) -> None:
        pipeline.mailbox("a").put(Frame(image, index, time.monotonic(), STAMP, original_size=(320, 320)))

    pipeline.start()
    try:
        for index in range(3):
            put(index)
            assert wait_for(lambda n=index + 1: len(counts) >= n), f"pass {index + 1} never came"
        overlay = pipeline.slots[0].overlay
        assert overlay is not None and (overlay.count, overlay.smoothed, overlay.people) == (1, 4.0, 4)
        third = counts[2]
        assert (third.count, third.smoothed) == (1, 4.0)
        put(3)  # the fourth pass blocks: frame 3 is drawn with the third pass's overlay
        assert wait_for(lambda: cam.latest_frame_index == 3), cam.latest_frame_index
        shown = cam.latest_frame
    finally:
        detector.release.set()
        pipeline.stop()
    assert shown is not None
    placement = fit((320, 320), (160, 160))

    def drawn(headline: int, raw: int | None) -> np.ndarray:
        out = compose(image, placement, (320, 320))
        draw(out, placement, overlay.boxes, overlay.counted, headline, "Hall", None, STAMP, raw=raw)
        return draw_tracks(out, placement, overlay, camera)  # the track ids and trails on top

    assert np.array_equal(shown, drawn(people_count(third.smoothed), raw=third.count))
    assert not np.array_equal(shown, drawn(1, raw=1))  # not the raw count as the headline
    assert not np.array_equal(shown, drawn(4, raw=None))  # and the raw count is written beside it


def test_people_count_rounds_half_up_like_javascript_math_round() -> None:
    assert [people_count(v) for v in (0.0, 2.4, 2.5, 3.5, 8.6, 12.0)] == [0, 2, 3, 4, 9, 12]
    assert people_count(float("nan")) == 0


def test_fps_cap_keeps_every_frame_of_a_source_at_its_own_rate_whatever_the_jitter() -> None:
    period = 1 / 12
    arrivals = []
    for i in range(120):  # 12 fps, every 4th frame 30 ms late; the frame after it on time
        arrivals.append(50.0 + i * period + (0.030 if i % 4 == 1 else 0.0))
    cap = RateCap(12.0)
    kept = sum(cap.admit(t) for t in arrivals)
    # the old rule (a gap under 0.95 of the period is skipped) dropped the frame after every late one
    last, old_kept = -1e9, 0
    for t in arrivals:
        if t - last >= 0.95 * period:
            old_kept, last = old_kept + 1, t
    assert old_kept < 100
    assert kept == 120 and cap.skipped == 0


def test_fps_cap_halves_a_source_at_twice_its_rate_and_restarts_after_a_gap() -> None:
    cap = RateCap(15.0)
    arrivals = [10.0 + i / 30 for i in range(60)]  # 30 fps for 2 s
    assert sum(cap.admit(t) for t in arrivals) == 30 and cap.skipped == 30
    # a 3 s pause (the source stalled): the next frame is kept at once, then the grid goes on
    assert cap.admit(15.0) and not cap.admit(15.0 + 1 / 30) and cap.admit(15.0 + 2 / 30)
    assert RateCap(None).admit(0.0) and RateCap(None).admit(0.0)  # no cap: everything
