"""The daemon tracks as ``occupancy detect --track`` does: the tracker sees boxes down to its low score,
the count, the published boxes and the history only those at or over the counting threshold.

The detectors are real ``sarm-tiny`` weights that find the same 16 boxes in every frame, each at
one score (``daemon_media.make_constant_weights``), counting at 0.5: the tracker's low score is
then 0.5 / 3, its birth score 0.6 and its confirm (mean) score 0.75. A pass's scores are chosen
by swapping detectors between passes, as a weights reload does.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import daemon_media as dm
import pytest
from polling import wait_until
from test_pipeline_detect import make_hub

import models
from service.app import load_configured_detector
from service.config.model import CameraConfig, DaemonConfig, ModelConfig, VideoConfig
from service.pipeline import Pipeline
from service.sources.frame import Frame
from service.types import CountSnapshot

SCORES = {"high": 0.95, "under": 0.3, "fair": 0.65, "none": 0.0}
"""Each detector's score: confident; between the low score and the counting threshold; over the
counting and the birth scores but under the confirm score; no box."""


@pytest.fixture(scope="module")
def weights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("scored")
    return {k: dm.make_constant_weights(root / f"{k}.pt", score=s) for k, s in SCORES.items()}


@pytest.fixture(scope="module")
def detectors(weights: dict[str, Path]) -> dict[str, models.Detector]:
    return {k: models.load_detector(path) for k, path in weights.items()}


def _camera(camera_id: str, **tracking: object) -> CameraConfig:
    return CameraConfig.model_validate({"id": camera_id, "source": "x", "tracking": tracking})


def _run(
    cameras: Sequence[CameraConfig], schedule: Sequence[models.Detector]
) -> tuple[Pipeline, dict[str, list[CountSnapshot]]]:
    """One pass per detector of ``schedule`` (320 x 320 frames), swapped in between passes; every
    camera's snapshots, in pass order."""
    hub = make_hub(*(c.id for c in cameras))
    pipeline = Pipeline(cameras, hub, schedule[0], ModelConfig(smoothing_window=1), VideoConfig())
    got: dict[str, list[CountSnapshot]] = {c.id: [] for c in cameras}
    for camera in cameras:
        hub.get(camera.id).counts.subscribe(got[camera.id].append)  # type: ignore[union-attr]
    pipeline.start()
    try:
        for i, detector in enumerate(schedule):
            if i and detector is not schedule[i - 1]:
                pipeline.detect.swap("", detector)
            for camera in cameras:
                image = dm.moving_frame(i, 320, 320)
                pipeline.mailbox(camera.id).put(
                    Frame(image, i, time.monotonic(), time.time(), original_size=(320, 320))
                )
            assert wait_until(lambda i=i: all(len(v) > i for v in got.values()), timeout=20.0)
    finally:
        pipeline.stop()
    return pipeline, got


def _ids(snapshot: CountSnapshot) -> dict[tuple[int, int], int | None]:
    return {(round(d.box[0]), round(d.box[1])): d.track_id for d in snapshot.detections}


def test_people_scoring_under_the_counting_threshold_keep_their_tracks(detectors) -> None:  # type: ignore[no-untyped-def]
    # max_lost 1 (5 at the rim): without the low-score boxes every track would be dropped in 6 passes
    tracked = _camera("a", count="tracks", max_lost=1, hold_passes=0)
    plain = _camera("b", max_lost=1)  # count: detections
    high, under = detectors["high"], detectors["under"]
    pipeline, got = _run([tracked, plain], [high, *[under] * 6, high])
    a, b = got["a"], got["b"]
    assert sorted(_ids(a[0]).values()) == list(range(1, 17))  # the first pass confirms at once
    for snapshot in a[1:7] + b[1:7]:  # the tracker had them; nothing under 0.5 is published
        assert snapshot.detections == ()
    assert [s.count for s in a[1:7]] == [16] * 6  # count: tracks: confirmed tracks seen by any box
    assert [s.count for s in b] == [16, 0, 0, 0, 0, 0, 0, 16]  # count: detections ignores them
    assert _ids(a[7]) == _ids(a[0]) and _ids(b[7]) == _ids(b[0])  # the same people, the same ids
    tracker = pipeline.slots[0].tracking.tracker  # type: ignore[union-attr]
    assert len(tracker.tracks) == 16 and all(t.confirmed and t.lost == 0 for t in tracker.tracks)
    overlay = pipeline.slots[0].overlay
    assert overlay is not None and len(overlay.boxes) == 16 and (overlay.track_ids > 0).all()  # type: ignore[operator]


def test_a_static_box_under_the_confirm_score_never_gets_an_id(detectors) -> None:  # type: ignore[no-untyped-def]
    # the first pass has no box (its boxes would be confirmed at once); then 16 still boxes at 0.65
    _, got = _run([_camera("a")], [detectors["none"], *[detectors["fair"]] * 8])
    snapshots = got["a"][1:]
    assert all(s.count == 16 and len(s.detections) == 16 for s in snapshots)  # counted and published
    assert all(d.track_id is None for s in snapshots for d in s.detections)  # but never tracked


def test_tracking_off_publishes_nothing_under_the_counting_threshold(detectors) -> None:  # type: ignore[no-untyped-def]
    high, under = detectors["high"], detectors["under"]
    # a tracking camera on the same detector lowers its floor: the other must still not see those boxes
    pipeline, got = _run([_camera("on", count="tracks"), _camera("off", enabled=False)], [high, under, under])
    assert pipeline.detect.scoring[""].detector.conf_threshold == pytest.approx(0.5 / 3)
    assert [s.count for s in got["on"]] == [16, 16, 16]  # its tracker had the low-score boxes
    off = got["off"]
    assert off[0].count == 16 and all(d.track_id is None for d in off[0].detections)
    assert [(s.count, s.detections) for s in off[1:]] == [(0, ()), (0, ())]
    assert pipeline.slots[1].overlay is not None and len(pipeline.slots[1].overlay.boxes) == 0

    # alone, it runs the detector as it is
    pipeline, got = _run([_camera("off", enabled=False)], [under, high])
    assert pipeline.detect.scoring[""].detector is high and high.conf_threshold == 0.5
    assert [s.count for s in got["off"]] == [0, 16]


def test_the_configured_conf_threshold_is_the_counting_threshold(weights: dict[str, Path]) -> None:
    config = DaemonConfig.model_validate({"cameras": [{"id": "a", "source": "x"}]})
    config.model.conf_threshold = 0.7  # over the fair boxes' 0.65 (the weights' own threshold is 0.5)
    built = {}
    for key in ("high", "fair"):
        config.model.weights = weights[key]
        built[key] = load_configured_detector(config)
    pipeline, got = _run([_camera("a", count="tracks")], [built["high"], built["fair"], built["fair"]])
    a = got["a"]
    assert a[0].count == 16 and len(a[0].detections) == 16
    assert [(s.count, s.detections) for s in a[1:]] == [(16, ()), (16, ())]  # tracked, not published
    assert built["fair"].conf_threshold == 0.7  # the detector given is left as it is
    tracker = pipeline.slots[0].tracking.tracker  # type: ignore[union-attr]
    assert tracker.config.low_score == pytest.approx(0.7 / 3)
    assert tracker.config.birth_score == pytest.approx(0.8)
    assert pipeline.detect.scoring[""].detector.conf_threshold == pytest.approx(0.7 / 3)


def test_a_swap_to_another_counting_threshold_rescores_the_tracker_and_keeps_the_tracks(weights) -> None:  # type: ignore[no-untyped-def]
    high = models.load_detector(weights["high"])
    strict = models.load_detector(weights["high"], conf_threshold=0.8)
    pipeline, got = _run([_camera("a")], [high, high, strict, strict])
    ids = [_ids(s) for s in got["a"]]
    assert ids[3] == ids[0] and sorted(ids[0].values()) == list(range(1, 17))  # type: ignore[type-var]
    tracking = pipeline.slots[0].tracking
    assert tracking is not None and tracking.scores == (0.8, True)
    assert tracking.tracker.config.high_score == pytest.approx(0.9)  # 0.8 + 0.25, at most 0.9
    assert pipeline.detect.scoring[""].detector.conf_threshold == pytest.approx(0.8 / 3)
