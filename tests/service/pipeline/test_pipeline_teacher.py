"""The teacher worker beside the SARM worker (``model.detector: auto``): a learning camera is counted by
the teacher, a proven one by SARM and audited by the teacher, and audits that disagree hand it back.

Both "detectors" are real SARM networks whose heads ignore the image (``make_constant_weights``): the
SARM one finds a 4x4 grid of people in a 320 px frame, the stand-in teacher an 8x8 grid (or the same
4x4 grid, for audits that agree), so each count says which worker made it."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import daemon_media as dm
import pytest
from polling import wait_until

import models
from service.config.model import AutoConfig, CameraConfig, ModelConfig, VideoConfig
from service.counting import CameraCounting, FloorTeacher
from service.hub import Hub
from service.pipeline import Pipeline
from service.sources.frame import Frame
from service.types import Agreement, CameraInfo, CountingPhase

SARM_COUNT, TEACHER_COUNT = 16, 64
CAMERAS = ("learning", "plain")


@pytest.fixture(scope="module")
def grids(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    root = tmp_path_factory.mktemp("grids")
    sarm = models.load_detector(dm.make_constant_weights(root / "sarm.pt", level=2))
    wide = models.load_detector(dm.make_constant_weights(root / "wide.pt", level=1))
    return {"sarm": sarm, "teacher": FloorTeacher(wide, 0.35, 0.2), "same": FloorTeacher(sarm, 0.35, 0.2)}


def feed(pipeline: Pipeline, ids: tuple[str, ...], stop: threading.Event) -> None:
    index = 0
    while not stop.is_set():
        for camera in ids:
            image = dm.moving_frame(index, 320, 320)
            pipeline.mailbox(camera).put(
                Frame(image, index, time.monotonic(), time.time(), original_size=(320, 320))
            )
        index += 1
        stop.wait(0.05)


@contextlib.contextmanager
def running(pipeline: Pipeline) -> Iterator[None]:
    """The pipeline started, with frames fed to both cameras every 50 ms."""
    stop = threading.Event()
    feeder = threading.Thread(target=feed, args=(pipeline, CAMERAS, stop), daemon=True)
    pipeline.start()
    feeder.start()
    try:
        yield
    finally:
        stop.set()
        feeder.join(2)
        pipeline.stop()


def build(
    tmp_path: Path, teacher: object, sarm: object, **auto: float
) -> tuple[Pipeline, Hub, CameraCounting]:
    hub = Hub([CameraInfo(i, i, "test") for i in CAMERAS])
    model = ModelConfig(
        auto=AutoConfig.model_validate(
            {"teacher_hz": 20, "audit_interval_s": 0.05, "audit_window": 4, **auto}
        ),
        smoothing_window=1,
    )
    cam = hub.get("learning")
    assert cam is not None
    counting = CameraCounting("learning", model.auto, tmp_path, sarm_conf=0.5, teacher_conf=0.35,
                              teacher_floor=0.2, publish=cam.counting.publish)  # fmt: skip
    cameras = [
        CameraConfig.model_validate({"id": i, "source": "x", "tracking": {"enabled": False}}) for i in CAMERAS
    ]
    pipeline = Pipeline(
        cameras,
        hub,
        sarm,
        model,
        VideoConfig(),
        teacher=teacher,
        countings={"learning": counting},  # type: ignore[arg-type]
    )
    return pipeline, hub, counting


def latest(hub: Hub, camera: str) -> int | None:
    cam = hub.get(camera)
    snap = cam.counts.latest if cam is not None else None
    return snap.count if snap is not None else None


def test_the_teacher_counts_a_learning_camera_and_sarm_the_others_then_sarm_takes_over(
    tmp_path: Path, grids: dict[str, object]
) -> None:
    pipeline, hub, counting = build(tmp_path, grids["teacher"], grids["sarm"], audit_interval_s=3600)
    assert pipeline.teacher is not None
    with running(pipeline):
        assert wait_until(
            lambda: latest(hub, "learning") == TEACHER_COUNT and latest(hub, "plain") == SARM_COUNT, 30
        )
        assert pipeline.teacher.passes > 0 and counting.uses_teacher
        counting.adapted(Agreement(0.95, 0.0, 10))
        assert wait_until(lambda: latest(hub, "learning") == SARM_COUNT, 30)
        assert counting.phase is CountingPhase.PROVEN and pipeline.teacher.audits == 0


def test_audits_that_agree_keep_a_camera_proven(tmp_path: Path, grids: dict[str, object]) -> None:
    pipeline, _, counting = build(tmp_path, grids["same"], grids["sarm"])
    counting.adapted(Agreement(0.95, 0.0, 10))
    with running(pipeline):
        assert wait_until(lambda: pipeline.teacher is not None and pipeline.teacher.audits >= 4, 30)
    assert counting.phase is CountingPhase.PROVEN and counting.status.agreement.ap50 == pytest.approx(1.0)


def test_audits_that_disagree_hand_a_proven_camera_back_to_the_teacher(
    tmp_path: Path, grids: dict[str, object]
) -> None:
    pipeline, hub, counting = build(tmp_path, grids["teacher"], grids["sarm"])
    counting.adapted(Agreement(0.95, 0.0, 10))
    with running(pipeline):
        assert wait_until(lambda: latest(hub, "learning") == SARM_COUNT, 30)
        assert wait_until(lambda: counting.phase is CountingPhase.DRIFTED, 30)
        assert wait_until(lambda: latest(hub, "learning") == TEACHER_COUNT, 30)
        assert latest(hub, "plain") == SARM_COUNT  # the other camera never left SARM
        cam = hub.get("learning")
        assert cam is not None and cam.counting.latest is not None
        assert (
            cam.counting.latest.phase is CountingPhase.DRIFTED and cam.counting.latest.detector == "teacher"
        )
