"""The detection worker and the whole pipeline on the hub, with a real detector from a weights file."""

from __future__ import annotations

import dataclasses
import threading
import time

import av
import daemon_media as dm
import numpy as np
from polling import wait_until

from service.config.model import CameraConfig, CircleRoi, ModelConfig, VideoConfig
from service.hub import CameraHub, Hub
from service.pipeline import Pipeline
from service.sources.frame import Frame
from service.types import CameraInfo, CountSnapshot, VideoSample


def make_hub(*ids: str) -> Hub:
    return Hub([CameraInfo(i, i, "test") for i in ids])


def frame(index: int, width: int = 320, height: int = 320, scale: float = 1.0) -> Frame:
    image = dm.moving_frame(index, width, height)
    size = (round(width * scale), round(height * scale))
    return Frame(image, index, time.monotonic(), time.time(), scale=scale, original_size=size)


def wait_counts(
    hub: Hub, ids: tuple[str, ...], n: int, timeout: float = 20.0
) -> dict[str, list[CountSnapshot]]:
    got: dict[str, list[CountSnapshot]] = {i: [] for i in ids}
    done = threading.Event()

    def listener(snapshot: CountSnapshot) -> None:
        got[snapshot.camera].append(snapshot)
        if all(len(v) >= n for v in got.values()):
            done.set()

    for i in ids:
        hub.get(i).counts.subscribe(listener)  # type: ignore[union-attr]
    assert done.wait(timeout), {k: len(v) for k, v in got.items()}
    return got


def test_counts_inside_roi_are_published_with_boxes_in_original_pixels(constant_detector) -> None:  # type: ignore[no-untyped-def]
    hub = make_hub("a", "b")
    # the detector's grid for a 320 px frame: centres at 40, 120, 200, 280 on each axis (16 boxes)
    cameras = [
        CameraConfig(id="a", source="x"),
        CameraConfig(id="b", source="y", roi=CircleRoi(cx=320, cy=320, r=170)),  # original pixels (scale 2)
    ]
    pipeline = Pipeline(cameras, hub, constant_detector, ModelConfig(smoothing_window=3), VideoConfig())
    pipeline.start()
    try:
        pipeline.mailbox("a").put(frame(0))
        pipeline.mailbox("b").put(frame(0, scale=2.0))
        got = wait_counts(hub, ("a", "b"), 1)
    finally:
        pipeline.stop()
    a, b = got["a"][0], got["b"][0]
    assert a.count == 16 and len(a.detections) == 16 and a.smoothed == 16.0
    centres_a = sorted({round(d.box[0]) for d in a.detections})
    assert centres_a == [40, 120, 200, 280]
    # b's frame stands for a 640 px original: boxes doubled, and only centres within 170 px of (320, 320)
    centres_b = {(round(d.box[0]), round(d.box[1])) for d in b.detections}
    assert centres_b == {(240, 240), (240, 400), (400, 240), (400, 400)} and b.count == 4
    assert a.latency_s > 0 and a.frame == 0
    assert hub.get("a").counters.detections_run == 1  # type: ignore[union-attr]


def test_frames_from_several_cameras_share_one_forward_pass(constant_detector) -> None:  # type: ignore[no-untyped-def]
    ids = ("a", "b", "c")
    hub = make_hub(*ids)
    pipeline = Pipeline(
        [CameraConfig(id=i, source="x") for i in ids], hub, constant_detector, ModelConfig(), VideoConfig()
    )
    for i in ids:
        pipeline.mailbox(i).put(frame(0))  # all waiting before the worker starts
    pipeline.start()
    try:
        wait_counts(hub, ids, 1)
    finally:
        pipeline.stop()
    assert pipeline.detect.batch_sizes[0] == 3
    assert pipeline.detect.passes == 1


def put_encoded(pipeline: Pipeline, cam: CameraHub, index: int) -> None:
    """Put frame ``index`` into camera ``a``'s mailbox and wait until the output has encoded it."""
    pipeline.mailbox("a").put(frame(index))
    assert wait_until(lambda: cam.counters.frames_encoded > index, 20), f"frame {index} was not encoded"


def test_detect_hz_holds_passes_back_until_the_interval_is_over(constant_detector) -> None:  # type: ignore[no-untyped-def]
    hub = make_hub("a")
    cam = hub.get("a")
    assert cam is not None
    model = ModelConfig(detect_hz=0.01)  # a pass, then none for 100 s
    pipeline = Pipeline([CameraConfig(id="a", source="x")], hub, constant_detector, model, VideoConfig())
    pipeline.start()
    try:
        put_encoded(pipeline, cam, 0)
        assert wait_until(lambda: cam.counters.detections_run == 1, 20), "no first pass"
        for i in range(1, 31):
            put_encoded(pipeline, cam, i)
    finally:
        pipeline.stop()
    # 30 newer frames annotated and encoded, none of them counted: the limit held them back
    assert cam.counters.detections_run == 1 and cam.counters.frames_encoded == 31


def test_detect_hz_lets_passes_go_on_while_frames_come(constant_detector) -> None:  # type: ignore[no-untyped-def]
    hub = make_hub("a")
    cam = hub.get("a")
    assert cam is not None
    model = ModelConfig(detect_hz=20)
    pipeline = Pipeline([CameraConfig(id="a", source="x")], hub, constant_detector, model, VideoConfig())
    pipeline.start()
    fed = 0

    def three_passes() -> bool:
        nonlocal fed
        put_encoded(pipeline, cam, fed)
        fed += 1
        return cam.counters.detections_run >= 3

    try:
        assert wait_until(three_passes, 60, 0), f"{cam.counters.detections_run} passes for {fed} frames"
    finally:
        pipeline.stop()


def test_every_frame_is_annotated_encoded_and_published(constant_detector) -> None:  # type: ignore[no-untyped-def]
    hub = make_hub("a")
    cam = hub.get("a")
    assert cam is not None
    samples: list[VideoSample] = []
    format_before_first_sample: list[bool] = []

    def on_sample(sample: VideoSample) -> None:
        if not samples:
            format_before_first_sample.append(cam.video_format is not None)
        samples.append(sample)

    cam.video.subscribe(on_sample)
    video = VideoConfig(max_side=160, gop=5)
    pipeline = Pipeline(
        [CameraConfig(id="a", source="x", name="Hall")], hub, constant_detector, ModelConfig(), video
    )
    pipeline.start()
    try:
        start, wall = time.monotonic(), time.time()
        for i in range(12):  # each frame waits for the last one's sample: a loaded machine drops none
            at = i / 15  # a 15 fps camera's times, whatever the machine's load
            f = dataclasses.replace(frame(i), arrival=start + at, timestamp=wall + at)
            pipeline.mailbox("a").put(f)
            wait_until(lambda i=i: len(samples) > i, 10)
    finally:
        pipeline.stop()
    assert format_before_first_sample == [True]
    assert len(samples) == 12 and cam.counters.frames_encoded == 12
    assert [s.keyframe for s in samples[:6]] == [True, False, False, False, False, True]
    pts = [s.pts for s in samples]
    assert pts == sorted(pts) and 0.5 < (pts[-1] - pts[0]) / 90000 < 1.5  # ~11 frames at 15 fps
    fmt = cam.video_format
    assert fmt is not None and (fmt.width, fmt.height) == (160, 160)
    assert cam.latest_frame is not None and cam.latest_frame.shape == (160, 160, 3)
    assert cam.latest_frame_index == 11
    decoder = av.CodecContext.create("h264", "r")
    decoded = [f for s in samples for f in decoder.decode(av.Packet(s.data))]
    decoded += decoder.decode(None)
    assert len(decoded) == 12 and decoded[-1].width == 160
    # boxes were drawn: the annotated frame differs from the plain scaled frame
    plain = dm.moving_frame(11, 160, 160).astype(np.int16)
    assert np.abs(cam.latest_frame.astype(np.int16) - plain).max() > 100


def test_a_failing_detector_is_contained(constant_detector) -> None:  # type: ignore[no-untyped-def]
    class Flaky:
        calls = 0
        conf_threshold = constant_detector.conf_threshold

        def detect_batch(self, frames):  # type: ignore[no-untyped-def]
            self.calls += 1
            if self.calls == 1:
                raise RuntimeError("boom")
            return constant_detector.detect_batch(frames)

    hub = make_hub("a")
    flaky = Flaky()
    pipeline = Pipeline([CameraConfig(id="a", source="x")], hub, flaky, ModelConfig(), VideoConfig())
    pipeline.start()
    try:
        pipeline.mailbox("a").put(frame(0))
        got = wait_counts(hub, ("a",), 1)
    finally:
        pipeline.stop()
    assert pipeline.detect.errors == 1 and got["a"][0].count == 16


def test_resolution_change_is_letterboxed_into_the_same_stream(constant_detector) -> None:  # type: ignore[no-untyped-def]
    hub = make_hub("a")
    cam = hub.get("a")
    assert cam is not None
    samples: list[VideoSample] = []
    cam.video.subscribe(samples.append)
    pipeline = Pipeline(
        [CameraConfig(id="a", source="x")], hub, constant_detector, ModelConfig(), VideoConfig(gop=4)
    )
    pipeline.start()
    try:
        for i in range(12):  # each frame waits for the last one's sample: a loaded machine drops none
            height = 320 if i < 6 else 160  # then the camera switched to 2:1
            pipeline.mailbox("a").put(frame(i, 320, height))
            assert wait_until(lambda i=i: len(samples) > i, 10), f"no sample for frame {i}"
    finally:
        pipeline.stop()
    assert len(samples) == 12 and pipeline.outputs[0].errors == 0
    decoder = av.CodecContext.create("h264", "r")
    decoded = [f for s in samples for f in decoder.decode(av.Packet(s.data))] + list(decoder.decode(None))
    assert {(f.width, f.height) for f in decoded} == {(320, 320)}
    last = decoded[-1].to_ndarray(format="bgr24")
    band, picture = last[:80].astype(float), last[80:240].astype(float)
    assert band.mean() < 30 < picture.mean()  # black letterbox band above the 320x160 picture
