"""Change gating (``model.max_carry_s``): a camera whose picture did not change since its last pass
is not detected again, its count stands marked as carried, until ``max_carry_s`` have passed; a
changed frame is detected at once; ``max_carry_s: 0`` detects every new frame.

A real pipeline and a real SARM network whose head ignores the image (``make_constant_weights``: a
4x4 grid of people in a 320 px frame, 64 for the stand-in teacher); the "still" camera gets the
same picture under new frame indices, as a camera looking at a room where nothing moves."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import daemon_media as dm
import numpy as np
import pytest
from polling import wait_until

import models
from service.config.model import AutoConfig, CameraConfig, ModelConfig, VideoConfig
from service.counting import CameraCounting, FloorTeacher
from service.hub import CameraHub, Hub
from service.pipeline import Pipeline
from service.sources.frame import Frame
from service.types import CameraInfo, CountSnapshot

SARM_COUNT, TEACHER_COUNT = 16, 64
STILL = dm.moving_frame(0, 320, 320)


@pytest.fixture(scope="module")
def grids(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    root = tmp_path_factory.mktemp("grids")
    sarm = models.load_detector(dm.make_constant_weights(root / "sarm.pt", level=2))
    wide = models.load_detector(dm.make_constant_weights(root / "wide.pt", level=1))
    return {"sarm": sarm, "teacher": FloorTeacher(wide, 0.35, 0.2)}


class Feed:
    """Puts a frame into camera ``a``'s mailbox every 20 ms: ``image`` (settable) under a new index."""

    def __init__(self, pipeline: Pipeline, camera: str = "a") -> None:
        self.mailbox, self.image, self.index = pipeline.mailbox(camera), STILL, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.put(self.image)
            self._stop.wait(0.02)

    def put(self, image: np.ndarray) -> int:
        index, self.index = self.index, self.index + 1
        self.mailbox.put(Frame(image, index, time.monotonic(), time.time(), original_size=(320, 320)))
        return index

    def start(self) -> Feed:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)


class Counts:
    """Every snapshot camera ``cam`` publishes, in order."""

    def __init__(self, cam: CameraHub) -> None:
        self.items: list[CountSnapshot] = []
        self._lock = threading.Lock()
        cam.counts.subscribe(self._add)

    def _add(self, snapshot: CountSnapshot) -> None:
        with self._lock:
            self.items.append(snapshot)

    def all(self) -> list[CountSnapshot]:
        with self._lock:
            return list(self.items)

    def carried(self) -> list[CountSnapshot]:
        return [s for s in self.all() if s.carried]

    def detected(self) -> list[CountSnapshot]:
        return [s for s in self.all() if not s.carried]


@contextmanager
def pipeline_of(
    detector: object, model: ModelConfig, **kwargs: object
) -> Iterator[tuple[Pipeline, CameraHub]]:
    hub = Hub([CameraInfo("a", "a", "test")])
    cam = hub.get("a")
    assert cam is not None
    camera = CameraConfig.model_validate({"id": "a", "source": "x", "tracking": {"enabled": False}})
    pipeline = Pipeline([camera], hub, detector, model, VideoConfig(), **kwargs)  # type: ignore[arg-type]
    pipeline.start()
    try:
        yield pipeline, cam
    finally:
        pipeline.stop()


def test_a_still_scene_is_carried_and_marked_then_detected_again_after_max_carry_s(constant_detector) -> None:  # type: ignore[no-untyped-def]
    with pipeline_of(constant_detector, ModelConfig(max_carry_s=0.5, smoothing_window=1)) as (pipeline, cam):
        counts = Counts(cam)
        feed = Feed(pipeline).start()
        try:
            assert wait_until(lambda: len(counts.detected()) >= 3 and counts.carried(), 30), (
                f"{len(counts.detected())} passes, {len(counts.carried())} carried"
            )
        finally:
            feed.stop()
    first, carried = counts.detected()[0], counts.carried()[0]
    assert carried.count == first.count == SARM_COUNT and carried.detections == first.detections
    assert carried.frame > first.frame and carried.carried_s is not None and carried.carried_s > 0
    doc = carried.count_json()
    assert doc["carried"] is True and doc["carried_s"] == round(carried.carried_s, 3)
    assert first.count_json()["carried"] is False and first.count_json()["carried_s"] == 0.0
    assert cam.counters.detections_carried == pipeline.detect.carried > 0
    assert cam.counters.detections_run == pipeline.detect.passes  # a carried count ran no pass


def test_a_changed_frame_is_detected_at_once(constant_detector) -> None:  # type: ignore[no-untyped-def]
    # max_carry_s 60: within the test only a change can bring another pass
    with pipeline_of(constant_detector, ModelConfig(max_carry_s=60)) as (pipeline, cam):
        counts = Counts(cam)
        feed = Feed(pipeline).start()
        try:
            assert wait_until(lambda: len(counts.carried()) >= 5, 30), "no carried counts"
            assert cam.counters.detections_run == 1  # the still picture was detected once
            moved = dm.moving_frame(37, 320, 320)  # the blobs elsewhere
            feed.image = moved
            assert wait_until(lambda: cam.counters.detections_run >= 2, 30), "the change was not detected"
        finally:
            feed.stop()
    detected = counts.detected()
    assert len(detected) >= 2 and all(s.carried_s is None for s in detected)
    # the second pass was on the changed picture; what followed it is carried from that pass
    later = [s for s in counts.carried() if s.frame > detected[1].frame]
    assert all(s.count == detected[1].count for s in later)


def test_gating_off_detects_every_new_frame(constant_detector) -> None:  # type: ignore[no-untyped-def]
    with pipeline_of(constant_detector, ModelConfig(max_carry_s=0)) as (pipeline, cam):
        counts = Counts(cam)
        feed = Feed(pipeline)  # not started: one frame at a time, each counted before the next
        for i in range(6):
            feed.put(STILL)
            assert wait_until(lambda n=i + 1: len(counts.all()) >= n, 30), f"frame {i} was not counted"
    assert [s.frame for s in counts.all()] == list(range(6))
    assert not counts.carried() and cam.counters.detections_run == 6 and pipeline.detect.carried == 0


def test_the_teacher_worker_gates_a_learning_camera_too(tmp_path: Path, grids: dict[str, object]) -> None:
    model = ModelConfig(
        max_carry_s=60, auto=AutoConfig(teacher_hz=20, audit_interval_s=3600), smoothing_window=1
    )
    hub = Hub([CameraInfo("a", "a", "test")])
    cam = hub.get("a")
    assert cam is not None
    counting = CameraCounting("a", model.auto, tmp_path, sarm_conf=0.5, teacher_conf=0.35,
                              teacher_floor=0.2, publish=cam.counting.publish)  # fmt: skip
    assert counting.uses_teacher  # a new camera is learning: the teacher counts it
    camera = CameraConfig.model_validate({"id": "a", "source": "x", "tracking": {"enabled": False}})
    pipeline = Pipeline([camera], hub, grids["sarm"], model, VideoConfig(),  # type: ignore[arg-type]
                        teacher=grids["teacher"], countings={"a": counting})  # type: ignore[arg-type]  # fmt: skip
    assert pipeline.teacher is not None
    counts = Counts(cam)
    pipeline.start()
    feed = Feed(pipeline).start()
    try:
        assert wait_until(lambda: len(counts.carried()) >= 3, 60), "no carried teacher counts"
        assert pipeline.teacher.passes == 1 and pipeline.detect.passes == 0
        feed.image = dm.moving_frame(37, 320, 320)
        assert wait_until(lambda: pipeline.teacher is not None and pipeline.teacher.passes >= 2, 60)
    finally:
        feed.stop()
        pipeline.stop()
    assert all(s.count == TEACHER_COUNT for s in counts.all())
    assert pipeline.teacher.carried == len(counts.carried())
