"""The shipped COCO model and the fisheye teacher around it, on images with known answers."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from teacher_support import ASTRONAUT, ASTRONAUT_BOX, person_in_fisheye

from models.errors import WeightsError
from models.files import file_sha256
from models.iou import rotated_iou
from models.teacher import FisheyeTeacher, TeacherConfig, load_teacher
from models.teacher.nanodet import NANODET_FILE, NANODET_SHA256, NanoDet

PROVENANCE = NANODET_FILE.parent / "PROVENANCE.md"


@pytest.fixture(scope="module")
def nanodet() -> NanoDet:
    return NanoDet(threads=1)


@pytest.fixture(scope="module")
def teacher() -> FisheyeTeacher:
    return load_teacher(threads=1)


def test_shipped_model_matches_its_recorded_checksum_and_provenance() -> None:
    assert file_sha256(NANODET_FILE) == NANODET_SHA256
    text = PROVENANCE.read_text()
    assert NANODET_SHA256 in text
    assert f"{NANODET_FILE.stat().st_size:,} bytes" in text
    assert (NANODET_FILE.parent / "LICENSE.nanodet-Apache-2.0").is_file()
    assert re.search(r"Apache-2\.0", text) and re.search(r"MIT", text)


def test_a_damaged_model_file_is_refused(tmp_path: Path) -> None:
    copy = tmp_path / "nanodet.onnx"
    shutil.copy(NANODET_FILE, copy)
    data = bytearray(copy.read_bytes())
    data[len(data) // 2] ^= 0xFF
    copy.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match="checksum"):
        NanoDet(copy, expected_sha256=NANODET_SHA256)
    with pytest.raises(WeightsError, match="no such"):
        NanoDet(tmp_path / "missing.onnx")


def test_known_answer_on_an_upright_photo(nanodet: NanoDet) -> None:
    found = nanodet(cv2.imread(str(ASTRONAUT))[None])[0]
    best = int(np.argmax(found.scores))
    assert found.scores[best] == pytest.approx(0.74, abs=0.03)
    np.testing.assert_allclose(found.boxes[best], ASTRONAUT_BOX, atol=3.0)
    assert (found.scores >= 0.5).sum() == 1  # one person in the picture


def test_batch_gives_the_same_boxes_as_one_by_one(nanodet: NanoDet) -> None:
    image = cv2.imread(str(ASTRONAUT))
    batch = np.stack([image, image[:, ::-1].copy(), np.zeros_like(image)])
    together = nanodet(batch)
    alone = [nanodet(batch[i : i + 1])[0] for i in range(3)]
    for a, b in zip(together, alone, strict=True):
        np.testing.assert_allclose(a.boxes, b.boxes, atol=1e-3)
        np.testing.assert_allclose(a.scores, b.scores, atol=1e-5)
    assert len(together[2].scores) == 0  # nothing in a black image


def test_bad_images_are_refused(nanodet: NanoDet) -> None:
    with pytest.raises(ValueError, match="uint8"):
        nanodet.raw(np.zeros((1, 320, 320, 3), np.uint8))


@pytest.mark.parametrize("theta", [0.0, 100.0, 200.0, 290.0])
def test_teacher_finds_a_person_standing_radially_where_they_are(
    teacher: FisheyeTeacher, theta: float
) -> None:
    """One upright person turned into a fisheye frame at ``theta`` (not always a window's own
    direction): one confident box where they stand, angle radial, the size they have there.
    (The exact mapping is tested on a drawn bar in test_teacher_windows.py; a network's box on a
    photo turned by up to 15 degrees moves by a few percent of its size.)"""
    frame, expected = person_in_fisheye(theta)
    found = teacher.detect(frame)
    assert (found.scores >= 0.5).sum() == 1
    box = found.boxes[0]
    np.testing.assert_allclose(box[:2], expected[:2], atol=0.1 * expected[2])
    np.testing.assert_allclose(box[2:4], expected[2:4], rtol=0.15)
    assert abs((box[4] - expected[4] + 90.0) % 180.0 - 90.0) < 5.0
    iou = rotated_iou(
        torch.from_numpy(box[None].astype(np.float32)), torch.tensor(expected[None], dtype=torch.float32)
    )
    assert float(iou) > 0.7


def test_teacher_on_an_empty_frame_finds_nobody(teacher: FisheyeTeacher) -> None:
    found = teacher.detect(np.zeros((600, 800, 3), np.uint8))
    assert len(found) == 0 and found.boxes.shape == (0, 5)


def test_teacher_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="rotations"):
        TeacherConfig(rotations=0)
    with pytest.raises(ValueError, match="conf_threshold"):
        TeacherConfig(conf_threshold=1.5)
    with pytest.raises(ValueError, match="a frame must be"):
        load_teacher(threads=1).detect(np.zeros((10, 10), np.float32))  # type: ignore[arg-type]


def test_thresholds_override_and_are_reported() -> None:
    teacher = load_teacher(0.5, 0.3, threads=1)
    assert (teacher.conf_threshold, teacher.nms_threshold) == (0.5, 0.3)
    assert teacher.meta.conf_threshold == 0.5 and teacher.meta.model_sha256 == NANODET_SHA256


def test_public_api_exports_the_teacher() -> None:
    import models

    assert models.load_teacher is load_teacher and models.FisheyeTeacher is FisheyeTeacher


def test_teacher_on_the_real_frames(teacher: FisheyeTeacher, real_dir: Path) -> None:
    """Regression floor on real fisheye frames it never saw (figures in the README)."""
    from models.teacher.measure import measure, real_frames

    result = measure(load_teacher(0.05, threads=1).detect, real_frames(real_dir), conf=teacher.conf_threshold)
    assert result["crowded"]["ap50"] >= 0.62
    assert result["sparse"]["ap50"] >= 0.85
    assert result["sparse"]["count_mae"] <= 1.0
    assert result["office"]["frames"] == 3  # the office camera's three hand-labelled frames
    assert result["office"]["ap50"] >= 0.82
