"""The teacher's speed settings (issue 29): other window shapes through the same network, batching,
the plan cache, and the remap cut the profile compares with the warp (``bench.teacher_profile``)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from teacher_support import ASTRONAUT, ASTRONAUT_BOX, person_in_fisheye

from models.errors import WeightsError
from models.teacher import Disc, FisheyeTeacher, TeacherConfig, load_teacher
from models.teacher.nanodet import NANODET_FILE, NANODET_SHA256, NanoDet
from models.teacher.windows import cut_windows, plan_windows

EARLIER_SHA256 = "bd3393b13dfbf9148cce0908b4b459258a6ce898ed0dd05a8e42f48180c05301"
"""The shipped file before its image axes were named: the same model, axes fixed at 416."""


def test_the_shipped_file_is_the_earlier_one_with_its_image_axes_named(tmp_path: Path) -> None:
    onnx = pytest.importorskip("onnx", reason="the onnx package (a test dependency) reads the file")
    from models.teacher.convert import name_image_axes

    model = onnx.load(str(NANODET_FILE))
    for value, axes in ((model.graph.input[0], (1, 2)), *((o, (2, 3)) for o in model.graph.output)):
        dims = value.type.tensor_type.shape.dim
        for axis, size in zip(
            axes, (416, 416) if value.name == "images" else _head_sizes(value.name), strict=True
        ):
            dims[axis].dim_value = size
    fixed = tmp_path / "fixed.onnx"
    onnx.save(model, str(fixed))
    assert hashlib.sha256(fixed.read_bytes()).hexdigest() == EARLIER_SHA256
    name_image_axes(model)
    assert hashlib.sha256(model.SerializeToString()).hexdigest() == NANODET_SHA256
    with pytest.raises(WeightsError, match="its input is 416 x 416"):
        NanoDet(fixed, input_shape=(416, 256))  # a file with fixed axes runs at its own size only
    assert NanoDet(fixed).input_shape == (416, 416)


def _head_sizes(name: str) -> tuple[int, int]:
    side = 416 // int(name.rsplit("_", 1)[-1])
    return side, side


def test_other_input_shapes_run_and_find_the_same_person() -> None:
    image = cv2.imread(str(ASTRONAUT))
    wide = np.zeros((416, 480, 3), np.uint8)
    wide[:, :416] = image  # the photo with black beside it
    found = NanoDet(threads=1, input_shape=(416, 480))(wide[None])[0]
    best = int(np.argmax(found.scores))
    np.testing.assert_allclose(found.boxes[best], ASTRONAUT_BOX, atol=6.0)
    heads = NanoDet(threads=1, input_shape=(352, 224)).raw(np.zeros((2, 352, 224, 3), np.uint8))
    assert [h.shape for h in heads] == [(2, 124, 44, 28), (2, 124, 22, 14), (2, 124, 11, 7)]
    with pytest.raises(ValueError, match="352, 224, 3"):
        NanoDet(threads=1, input_shape=(352, 224)).raw(np.zeros((1, 416, 416, 3), np.uint8))
    with pytest.raises(ValueError, match="multiples of 32"):
        NanoDet(threads=1, input_shape=(416, 250))


@pytest.mark.parametrize("batch", [0, 3])
def test_batched_calls_give_the_same_boxes_as_one_window_at_a_time(batch: int) -> None:
    people = [person_in_fisheye(theta, size=768, scale=0.6)[0] for theta in (60.0, 200.0)]
    frame = np.maximum(*people)
    alone = FisheyeTeacher(TeacherConfig(batch=1), threads=1)
    together = FisheyeTeacher(TeacherConfig(batch=batch), threads=1)
    windows = cut_windows(frame, alone._plan(768, 768)[1], 416)
    for a, b in zip(alone.upright(windows), together.upright(windows), strict=True):
        np.testing.assert_allclose(a.boxes, b.boxes, atol=1e-3)
        np.testing.assert_allclose(a.scores, b.scores, atol=1e-5)
    a, b = alone.detect(frame), together.detect(frame)
    assert len(a) == len(b) and (a.scores >= 0.5).sum() == 2
    np.testing.assert_allclose(a.boxes, b.boxes, atol=1e-3)
    np.testing.assert_allclose(a.scores, b.scores, atol=1e-5)


def test_narrow_smaller_windows_still_find_a_person_where_they_stand() -> None:
    frame, expected = person_in_fisheye(100.0, size=1024, scale=0.6)
    teacher = load_teacher(threads=1, window_width=0.625, input_size=352)
    assert teacher.config.input_shape == (352, 224) and teacher.upright.input_shape == (352, 224)
    found = teacher.detect(frame)
    assert (found.scores >= 0.5).sum() == 1
    np.testing.assert_allclose(found.boxes[0, :2], expected[:2], atol=0.1 * expected[2])
    np.testing.assert_allclose(found.boxes[0, 2:4], expected[2:4], rtol=0.2)


def test_the_speed_settings_are_checked_and_the_input_width_rounds_to_32() -> None:
    assert TeacherConfig().input_shape == (416, 416)
    assert TeacherConfig(window_width=0.625).input_shape == (416, 256)  # 260 -> 256
    assert TeacherConfig(window_width=0.75, input_size=352).input_shape == (352, 256)  # 264 -> 256
    for bad, match in (({"input_size": 400}, "input_size"), ({"window_width": 0.2}, "window_width")):
        with pytest.raises(ValueError, match=match):
            TeacherConfig(**bad)
    with pytest.raises(ValueError, match="batch"):
        TeacherConfig(batch=-1)


def test_window_plans_are_made_once_per_frame_size_and_disc() -> None:
    teacher = load_teacher(threads=1)
    first = teacher._plan(800, 600)
    assert teacher._plan(800, 600) is first
    other = teacher._plan(1024, 1024)
    assert (
        other is not first and other[0] == Disc(512.0, 512.0, 512.0) and first[0] == Disc(400.0, 300.0, 300.0)
    )
    np.testing.assert_allclose(
        first[1][0].matrix[:, 2], plan_windows(first[0], rotations=24, side=300.0, size=416)[0].matrix[:, 2]
    )
    teacher.disc = Disc(400.0, 300.0, 250.0)  # a disc set later: a new plan for the same frame size
    assert teacher._plan(800, 600)[0] == Disc(400.0, 300.0, 250.0)
    teacher.config = replace(teacher.config, phase=7.5)  # a new config: a new plan
    assert [w.theta for w in teacher._plan(800, 600)[1][:2]] == [7.5, 22.5]


def test_one_remap_from_maps_cuts_what_the_warps_cut() -> None:
    from bench.teacher_profile import remap_cut, remap_maps

    frame = cv2.imread(str(ASTRONAUT))
    frame = cv2.resize(frame, (900, 700))
    disc = Disc.of_frame(900, 700)
    windows = plan_windows(disc, rotations=6, side=disc.radius, size=416, centre_rotations=1, width=256)
    warped = cut_windows(frame, windows, 416, 256)
    maps = remap_maps(windows, 416, 256)
    cut = remap_cut(frame, maps, len(windows))
    assert cut.shape == warped.shape == (7, 416, 256, 3)
    diff = np.abs(cut.astype(np.int16) - warped)
    assert diff.max() <= 1 and diff.mean() < 1e-3  # float maps: the warp's pixels, a few off by one
    fixed = remap_cut(frame, cv2.convertMaps(*maps, cv2.CV_16SC2), len(windows))
    fixed_diff = np.abs(fixed.astype(np.int16) - warped)
    assert fixed_diff.max() <= 4 and fixed_diff.mean() < 0.2  # fixed point: 1/32-pixel steps


def test_on_a_real_frame_every_batching_gives_the_same_boxes(real_dir: Path) -> None:
    frame = cv2.imread(str(real_dir / "Lunch2_000001.jpg"))
    assert frame is not None, f"{real_dir}: Lunch2_000001.jpg is missing from the real-frames folder"
    found = [load_teacher(0.05, threads=2, batch=b).detect(frame) for b in (1, 4, 0)]
    for other in found[1:]:
        assert len(other) == len(found[0])
        np.testing.assert_allclose(other.boxes, found[0].boxes, atol=1e-2)
        np.testing.assert_allclose(other.scores, found[0].scores, atol=1e-4)


def test_measure_averages_over_turns_of_the_windows(
    real_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from models.teacher.measure import main, measure, real_frames

    frames = [f for f in real_frames(real_dir) if f.image.name == "frame_10.jpg"]
    assert frames, f"{real_dir}: the office frame 10 is missing from the real-frames folder"
    args = ["--real", str(real_dir), "--detector", "teacher", "--only", "frame_10.jpg", "--repeat", "1"]
    main([*args, "--phases", "2", "--config", '{"window_width": 0.75}', "--json"])
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["detector"] == "teacher window_width=0.75 (mean of 2 phases)"
    office = row["office"]
    assert office["ap50"] == pytest.approx((office["ap50_0"] + office["ap50_1"]) / 2)
    plain = load_teacher(0.05, threads=2, window_width=0.75)  # turn 0: the windows as planned
    assert office["ap50_0"] == pytest.approx(measure(plain.detect, frames, conf=0.35)["office"]["ap50"])
