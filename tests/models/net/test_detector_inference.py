"""``Detector``/``load_detector``: boxes in original pixels, batches, thresholds from the weights."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from net_support import SCENE_BOXES, SCENE_SIZE, draw_scene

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


class MarkReader:
    """A stand-in network whose answer is known exactly: one person from head to feet.

    It finds the single red (head) and green (feet) pixels of each letterboxed input and emits the
    raw outputs (equation 2) of one confident box whose ``h`` axis runs from head to feet, as long
    as their distance and half as wide, at level 0, anchor 0; every other slot has confidence
    ``sigmoid(-20)``. Everything after the forward pass is the detector's own code.
    """

    name = "marks"
    STRIDES = (8, 16, 32)
    ANCHOR = (16.0, 32.0)

    def __call__(self, x: torch.Tensor) -> list[torch.Tensor]:
        b, _, size, _ = x.shape
        raw = [torch.zeros(b, 1, size // s, size // s, 6) for s in self.STRIDES]
        for r in raw:
            r[..., 5] = -20.0
        for i in range(b):
            head, feet = self._mark(x[i], 0), self._mark(x[i], 1)
            (cx, cy), (dx, dy) = (head + feet) / 2, feet - head
            h = math.hypot(dx, dy)
            angle = (math.degrees(math.atan2(-dx, dy)) + 90.0) % 180.0 - 90.0  # h axis (-sin, cos)
            gx, gy = math.floor(cx / 8), math.floor(cy / 8)
            off_x, off_y = cx / 8 - gx, cy / 8 - gy
            assert 0 < off_x < 1 and 0 < off_y < 1, (cx, cy)  # not on a cell edge: logit finite
            frac = (math.radians(angle) + math.pi) / (2 * math.pi)
            raw[0][i, 0, gy, gx] = torch.tensor(
                [
                    math.log(off_x / (1 - off_x)),
                    math.log(off_y / (1 - off_y)),
                    math.log(h / 2 / self.ANCHOR[0]),
                    math.log(h / self.ANCHOR[1]),
                    math.log(frac / (1 - frac)),
                    20.0,
                ]
            )
        return raw

    @staticmethod
    def _mark(image: torch.Tensor, channel: int) -> np.ndarray:
        """Centre ``(x, y)`` of the one input pixel that is bright in RGB ``channel`` only."""
        others = [c for c in range(3) if c != channel]
        found = (image[channel] > 0.9) & (image[others] < 0.1).all(dim=0)
        ys, xs = torch.nonzero(found, as_tuple=True)
        assert len(xs) == 1, f"expected one mark in channel {channel}, found {len(xs)}"
        return np.array([float(xs[0]) + 0.5, float(ys[0]) + 0.5])


def _marked_frame(width: int, height: int, head: tuple[int, int], feet: tuple[int, int]) -> np.ndarray:
    """A black BGR frame with a red 2x2 block at ``head`` and a green one at ``feet`` (top-left
    pixel ``(x, y)``, both even, so that a 2x letterbox shrink turns each into one exact pixel)."""
    frame = np.zeros((height, width, 3), np.uint8)
    for (x, y), colour in ((head, (0, 0, 255)), (feet, (0, 255, 0))):
        frame[y : y + 2, x : x + 2] = colour
    return frame


def _person(head: np.ndarray, feet: np.ndarray) -> np.ndarray:
    """The box from ``head`` to ``feet`` (points in frame pixels), worked out here independently."""
    d = feet - head
    angle = (math.degrees(math.atan2(-d[0], d[1])) + 90.0) % 180.0 - 90.0
    h = float(np.hypot(*d))
    return np.array([*(head + feet) / 2, h / 2, h, angle])


def _same_box(found: np.ndarray, expected: np.ndarray) -> None:
    np.testing.assert_allclose(found[:4], expected[:4], atol=1e-3)
    diff = (float(found[4]) - float(expected[4]) + 90.0) % 180.0 - 90.0
    assert abs(diff) < 1e-3, (found, expected)


def test_detector_boxes_in_original_pixels_and_turn_with_the_frame() -> None:
    meta = WeightsMeta(
        "marks", "none", 128, [[list(MarkReader.ANCHOR)], [[32.0, 64.0]], [[64.0, 128.0]]], [8, 16, 32]
    )
    detector = Detector(
        MarkReader(), meta, input_size=128, conf_threshold=0.5, nms_threshold=0.3, radial_angles=False
    )
    # 256 x 128: letterboxed at scale 1/2 with 32 rows of padding above and below.
    frame = _marked_frame(256, 128, head=(80, 20), feet=(104, 60))
    # Block centres: pixel edges at integers, so the 2x2 block at (80, 20) is centred on (81, 21).
    expected = _person(np.array([81.0, 21.0]), np.array([105.0, 61.0]))
    found = detector.detect(frame)
    assert len(found) == 1 and found.scores[0] > 0.99
    _same_box(found.boxes[0], expected)
    # Turned a quarter clockwise (128 x 256, padded left and right): a point (x, y) goes to
    # (H - y, x) with H = 128 the original height, and the angle grows by 90 degrees.
    turned_frame = cv2.rotate(frame, cv2.ROTATE_90_CLOCKWISE)
    turned = detector.detect(turned_frame)
    assert len(turned) == 1
    _same_box(
        turned.boxes[0],
        np.array([128 - expected[1], expected[0], expected[2], expected[3], expected[4] + 90]),
    )
    # Both sizes in one batch: each frame maps back through its own letterbox.
    both = detector.detect_batch([frame, turned_frame])
    np.testing.assert_array_equal(both[0].boxes, found.boxes)
    np.testing.assert_array_equal(both[1].boxes, turned.boxes)


def test_detector_gives_boxes_away_from_the_centre_the_radial_angle() -> None:
    meta = WeightsMeta(
        "marks", "none", 128, [[list(MarkReader.ANCHOR)], [[32.0, 64.0]], [[64.0, 128.0]]], [8, 16, 32]
    )
    detector = Detector(MarkReader(), meta, input_size=128, conf_threshold=0.5, nms_threshold=0.3)
    # A person drawn across the radial direction, up and left of the centre (128, 64) of a 256 x 128 frame.
    frame = _marked_frame(256, 128, head=(80, 20), feet=(104, 60))
    found = detector.detect(frame).boxes[0]
    own = _person(np.array([81.0, 21.0]), np.array([105.0, 61.0]))
    np.testing.assert_allclose(found[:4], own[:4], atol=1e-3)  # only the angle changes
    dx, dy = own[0] - 128.0, own[1] - 64.0
    radial = (math.degrees(math.atan2(-dx, dy)) + 90.0) % 180.0 - 90.0  # h axis along (dx, dy)
    assert abs(radial - own[4]) > 20.0
    _same_box(found, np.array([*own[:4], radial]))
    # At the centre there is no radial direction: the predicted angle stays.
    centred = _marked_frame(256, 128, head=(122, 54), feet=(128, 70))
    box = detector.detect(centred).boxes[0]
    _same_box(box, _person(np.array([123.0, 55.0]), np.array([129.0, 71.0])))


@pytest.mark.slow
def test_detector_batch_matches_single_frames_of_different_sizes(overfitted_tiny) -> None:
    model, _ = overfitted_tiny
    detector = Detector.from_model(  # the drawn people are not radial: the model's own angles
        model, input_size=SCENE_SIZE, conf_threshold=0.3, nms_threshold=0.3, radial_angles=False
    )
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
    detector = Detector.from_model(  # the decoded angles themselves, not the radial ones
        model, input_size=128, conf_threshold=0.0, nms_threshold=1.01, radial_angles=False
    )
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
