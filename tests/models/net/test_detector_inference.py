"""``Detector``/``load_detector``: boxes in original pixels, batches, thresholds from the weights."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from net_support import SCENE_BOXES, SCENE_SIZE, draw_scene, rot90_boxes

from models.boxes import angle_difference
from models.detector import Detections, Detector, load_detector
from models.net import build_model
from models.preprocess import Letterbox, letterbox
from models.weights import WeightsMeta, save_weights


def _match(
    found: np.ndarray, expected: np.ndarray, *, centre_px: float, side_rel: float, angle_deg: float
) -> None:
    """Every expected box has a found box within the tolerances (and as many of them)."""
    assert len(found) == len(expected), (found, expected)
    for box in expected:
        dist = np.hypot(found[:, 0] - box[0], found[:, 1] - box[1])
        j = int(np.argmin(dist))
        assert dist[j] < centre_px, (box, found[j])
        np.testing.assert_allclose(found[j, 2:4], box[2:4], rtol=side_rel)
        diff = float(angle_difference(torch.tensor(float(found[j, 4])), torch.tensor(float(box[4]))))
        assert abs(diff) < angle_deg, (box, found[j])


@pytest.mark.slow
def test_detector_boxes_in_original_pixels_and_turn_with_the_frame(overfitted_tiny) -> None:
    model, _ = overfitted_tiny
    detector = Detector.from_model(model, input_size=SCENE_SIZE, conf_threshold=0.3, nms_threshold=0.3)
    boxes = SCENE_BOXES[0]
    frame = cv2.resize(draw_scene(boxes), (2 * SCENE_SIZE, 2 * SCENE_SIZE), interpolation=cv2.INTER_LINEAR)
    big = boxes.copy()
    big[:, :4] *= 2
    big[:, :2] += 0.5  # pixel-centre convention of a 2x upscale
    found = detector.detect(frame)
    _match(
        found.boxes, big, centre_px=6.0, side_rel=0.2, angle_deg=25.0
    )  # the overfit is good to ~20 deg; a mapping bug is off by 90
    turned_frame = cv2.rotate(frame, cv2.ROTATE_90_CLOCKWISE)
    turned = detector.detect(turned_frame)
    _match(
        turned.boxes, rot90_boxes(found.boxes, frame.shape[0]), centre_px=4.0, side_rel=0.15, angle_deg=25.0
    )
    assert np.all(np.diff(found.scores) <= 0)


@pytest.mark.slow
def test_detector_batch_matches_single_frames_of_different_sizes(overfitted_tiny) -> None:
    model, _ = overfitted_tiny
    detector = Detector.from_model(model, input_size=SCENE_SIZE, conf_threshold=0.3, nms_threshold=0.3)
    a = draw_scene(SCENE_BOXES[0])
    b = cv2.resize(
        draw_scene(SCENE_BOXES[1]), (2 * SCENE_SIZE, 2 * SCENE_SIZE), interpolation=cv2.INTER_LINEAR
    )
    batch = detector.detect_batch([a, b])
    single = [detector.detect(a), detector.detect(b)]
    for one, many in zip(single, batch, strict=True):
        np.testing.assert_allclose(one.boxes, many.boxes, atol=1e-3)
        np.testing.assert_allclose(one.scores, many.scores, atol=1e-5)
    big = SCENE_BOXES[1].copy()
    big[:, :4] *= 2
    big[:, :2] += 0.5
    _match(batch[1].boxes, big, centre_px=6.0, side_rel=0.2, angle_deg=25.0)
    assert detector.detect_batch([]) == []


def test_detector_thresholds_travel_with_the_weights(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = build_model("sarm-tiny")
    meta = WeightsMeta.for_model(model, conf_threshold=0.42, nms_threshold=0.33, recipe={"cmd": "test"})
    save_weights(tmp_path / "w.pt", model, meta)
    detector = load_detector(tmp_path / "w.pt")
    assert (detector.conf_threshold, detector.nms_threshold, detector.input_size) == (0.42, 0.33, 256)
    assert detector.meta.recipe == {"cmd": "test"}
    overridden = load_detector(tmp_path / "w.pt", conf_threshold=0.1, nms_threshold=0.5, input_size=320)
    assert (overridden.conf_threshold, overridden.nms_threshold, overridden.input_size) == (0.1, 0.5, 320)
    frame = np.random.default_rng(0).integers(0, 255, (300, 400, 3), dtype=np.uint8)
    result = overridden.detect(frame)
    assert (
        isinstance(result, Detections) and result.boxes.dtype == np.float32 and result.boxes.shape[1:] == (5,)
    )
    assert result.scores.dtype == np.float32 and len(result) == len(result.scores)


def test_detector_low_threshold_decodes_and_maps_every_box(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = build_model("sarm-tiny").eval()
    detector = Detector.from_model(model, input_size=128, conf_threshold=0.0, nms_threshold=1.01)
    frame = np.random.default_rng(1).integers(0, 255, (200, 100, 3), dtype=np.uint8)
    found = detector.detect(frame)
    assert len(found) == 3 * (16 * 16 + 8 * 8 + 4 * 4)  # nothing suppressed at IoU threshold > 1
    rgb, box = letterbox(frame, 128)
    with torch.no_grad():
        from models.decode import decode_outputs
        from models.preprocess import to_tensor

        rows = decode_outputs(model(to_tensor(rgb)), model.anchors, model.strides)[0]
    best = rows[rows[:, 5].argmax()]
    np.testing.assert_allclose(
        found.boxes[0], box.to_original(best[None, :5]).numpy()[0], rtol=1e-4, atol=1e-3
    )


def test_detector_disc_mask_blacks_out_the_corners() -> None:
    model = build_model("sarm-tiny")
    detector = Detector.from_model(model, input_size=128, mask_disc=True)
    frame = np.full((256, 256, 3), 255, np.uint8)
    image, _ = detector._prepare(frame)
    assert image[0, 0].tolist() == [0, 0, 0] and image[64, 64].tolist() == [255, 255, 255]
    assert image[64, 1].tolist() == [255, 255, 255] and image[5, 5].tolist() == [0, 0, 0]


def test_letterbox_maps_boxes_both_ways() -> None:
    frame = np.zeros((300, 600, 3), np.uint8)
    frame[100:120, 200:260] = (0, 0, 255)  # red in BGR
    rgb, box = letterbox(frame, 128)
    assert rgb.shape == (128, 128, 3) and box == Letterbox(128 / 600, 0, 32, 128, 600, 300)
    assert rgb[32 + 23, 50].tolist() == [255, 0, 0]  # red in RGB, inside the scaled patch
    boxes = np.array([[230.0, 110, 60, 20, 15]], np.float32)
    there = box.to_input(boxes)
    np.testing.assert_allclose(
        there[0, :4], [230 * 128 / 600, 110 * 128 / 600 + 32, 12.8, 128 / 30], rtol=1e-5
    )
    np.testing.assert_allclose(box.to_original(there), boxes, rtol=1e-5)
    torch.testing.assert_close(box.to_original(torch.from_numpy(there)), torch.from_numpy(boxes))
