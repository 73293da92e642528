"""Tracking in the pipeline: track ids on the published boxes, the tracked count, zones and lines."""

from __future__ import annotations

import time

import daemon_media as dm
import numpy as np
import pytest
from polling import wait_until
from test_pipeline_detect import make_hub, wait_counts

from service.config.model import CameraConfig, ModelConfig, VideoConfig
from service.pipeline import Pipeline
from service.pipeline.track import CameraTracking
from service.sources.frame import Frame
from service.types import CountSnapshot


def _frame(index: int) -> Frame:
    image = dm.moving_frame(index, 320, 320)
    return Frame(image, index, time.monotonic(), time.time(), original_size=(320, 320))


def _passes(camera: CameraConfig, detector: object, frames: int) -> tuple[Pipeline, list[CountSnapshot]]:
    """Run ``frames`` frames through a pipeline of ``camera`` (id ``a``), one pass each; the stopped
    pipeline and the snapshots it published."""
    hub = make_hub("a")
    pipeline = Pipeline([camera], hub, detector, ModelConfig(smoothing_window=1), VideoConfig())  # type: ignore[arg-type]
    snapshots: list[CountSnapshot] = []
    hub.get("a").counts.subscribe(snapshots.append)  # type: ignore[union-attr]
    pipeline.start()
    try:
        for i in range(frames):
            pipeline.mailbox("a").put(_frame(i))
            assert wait_until(lambda i=i: len(snapshots) > i, timeout=20.0)
    finally:
        pipeline.stop()
    return pipeline, snapshots


def test_published_boxes_carry_stable_track_ids(constant_detector) -> None:  # type: ignore[no-untyped-def]
    camera = CameraConfig.model_validate({
        "id": "a", "source": "x",
        "zones": [{"id": "corner", "type": "polygon", "points": [[0, 0], [160, 0], [160, 160], [0, 160]]}],
        "tracking": {"count": "tracks"},
    })  # fmt: skip
    pipeline, snapshots = _passes(camera, constant_detector, 3)
    # the constant detector's 16 boxes: confirmed at once (first pass), the same ids on every pass
    ids = [sorted(d.track_id for d in s.detections if d.track_id is not None) for s in snapshots]
    assert ids[0] == list(range(1, 17)) and ids[1] == ids[0] and ids[2] == ids[0]
    by_box = [{(round(d.box[0]), round(d.box[1])): d.track_id for d in s.detections} for s in snapshots]
    assert by_box[0] == by_box[2]
    assert all(s.count == 16 for s in snapshots)
    assert all(d.to_json()["track_id"] == d.track_id for d in snapshots[-1].detections)
    overlay = pipeline.slots[0].overlay
    assert overlay is not None and overlay.track is not None
    assert [(z.zone, z.count) for z in overlay.track.zones] == [("corner", 4)]  # centres 40 and 120 per axis
    assert len(overlay.trails) == 16 and all(len(points) == 3 for _, points in overlay.trails)


def test_tracking_off_keeps_plain_boxes(constant_detector) -> None:  # type: ignore[no-untyped-def]
    hub = make_hub("a")
    camera = CameraConfig.model_validate({"id": "a", "source": "x", "tracking": {"enabled": False}})
    pipeline = Pipeline([camera], hub, constant_detector, ModelConfig(), VideoConfig())
    pipeline.start()
    try:
        pipeline.mailbox("a").put(_frame(0))
        snapshot = wait_counts(hub, ("a",), 1)["a"][0]
    finally:
        pipeline.stop()
    assert snapshot.count == 16 and all(d.track_id is None for d in snapshot.detections)
    assert "track_id" not in snapshot.detections[0].to_json()


def _boxes(*centres: tuple[float, float]) -> np.ndarray:
    return np.array([[x, y, 30, 60, 0] for x, y in centres], dtype=np.float32).reshape(-1, 5)


def test_camera_tracking_counts_a_door_and_keeps_restored_totals() -> None:
    camera = CameraConfig.model_validate({
        "id": "a", "source": "x",
        "lines": [{"id": "door", "points": [[100, 200], [300, 200]], "in_side": "right"}],
    })  # fmt: skip
    tracking = CameraTracking.from_config(camera, 640, 480, 0.5)
    tracking.restore_totals({"door": (7, 3), "gone": (1, 1)})
    crossings = []
    for k, y in enumerate(range(150, 260, 10)):  # one person walks down through the door (in)
        step = tracking.step(_boxes((200, y)), np.array([0.9]), timestamp=float(k))
        crossings += step.crossings
    assert [(c.direction, c.track_id) for c in crossings] == [("in", 1)]
    assert step.totals == {"door": (8, 3)}


def test_camera_tracking_holds_a_missed_track() -> None:
    camera = CameraConfig.model_validate({"id": "a", "source": "x", "tracking": {"hold_passes": 2}})
    tracking = CameraTracking.from_config(camera, 640, 480, 0.5)
    for _ in range(3):
        tracking.step(_boxes((200, 200)), np.array([0.9]), 0.0)
    held = [len(tracking.step(_boxes(), np.zeros(0), 0.0).held) for _ in range(4)]
    assert held == [1, 1, 0, 0]


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ({"lines": [{"id": "d", "points": [[5, 5], [5, 5]]}]}, "zero length"),
        ({"zones": [{"id": "z", "type": "circle", "cx": -5, "cy": 5, "r": 3}]}, "outside the image"),
        (
            {"lines": [{"id": "d", "points": [[0, 0], [5, 5]]}, {"id": "d", "points": [[0, 1], [5, 5]]}]},
            "twice",
        ),
    ],
)
def test_bad_zones_and_lines_are_refused(entry: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CameraConfig.model_validate({"id": "a", "source": "x", **entry})


def test_ids_trails_lines_and_zones_are_drawn() -> None:
    from service.pipeline.annotate import fit
    from service.pipeline.annotate_tracks import LINE, ZONE, draw_tracks
    from service.pipeline.detect import Overlay

    camera = CameraConfig.model_validate({
        "id": "a", "source": "x",
        "lines": [{"id": "door", "points": [[20, 300], [300, 300]]}],
        "zones": [{"id": "desk", "type": "circle", "cx": 250, "cy": 100, "r": 40}],
    })  # fmt: skip
    placement = fit((320, 320), (320, 320))
    blank = np.zeros((320, 320, 3), np.uint8)
    assert not draw_tracks(blank.copy(), placement, None, camera)[150:170, 60:100].any()  # no tracks: no id
    tracking = CameraTracking.from_config(camera, 320, 320, 0.5)
    for k in range(4):
        step = tracking.step(_boxes((80 + 5 * k, 160)), np.array([0.9]), float(k))
    overlay = Overlay(_boxes((95, 160)), np.array([True]), 1, 3, None, step.track_ids,
                      tuple((t, tuple(p)) for t, p in tracking.trails.items()), step)  # fmt: skip
    out = draw_tracks(blank.copy(), placement, overlay, camera)
    assert (out[300, 40:280] == LINE).all(axis=-1).any()  # the door line
    assert (out[55:145, 205:295] == ZONE).all(axis=-1).any()  # the zone's circle
    assert (out[145:165, 90:115] > 200).all(axis=-1).any()  # the id "1" in white by the box centre
    assert (out[158:163, 80:95] != 0).any()  # the trail behind it


@pytest.mark.parametrize("appearance", [True, False])
def test_tracker_gets_colour_descriptors_when_set(constant_detector, appearance: bool) -> None:  # type: ignore[no-untyped-def]
    camera = CameraConfig.model_validate({"id": "a", "source": "x", "tracking": {"appearance": appearance}})
    pipeline, snapshots = _passes(camera, constant_detector, 2)
    tracking = pipeline.slots[0].tracking
    assert tracking is not None and tracking.tracker.tracks
    features = [t.feature for t in tracking.tracker.tracks]
    if appearance:  # each track's running colour descriptor, from the frame under its box
        assert all(f is not None and f.shape == (6,) for f in features)
    else:
        assert all(f is None for f in features)
    assert [len(s.detections) for s in snapshots] == [16, 16]
