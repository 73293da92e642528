"""Augmentation moves boxes exactly with the pixels: drawn rectangles stay covered by their boxes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from train_support import box_polygon

from models.data.augment import (
    AugmentConfig,
    augment,
    compose,
    flip_matrix,
    random_geometry,
    rotation_matrix,
    simulate_low_light,
    transform_boxes,
    warp,
)

SIZE = 256


def box_mask(box: np.ndarray, size: int = SIZE) -> np.ndarray:
    mask = np.zeros((size, size), np.uint8)
    cv2.fillPoly(mask, [np.round(box_polygon(box) - 0.5).astype(np.int32)], 1)
    return mask.astype(bool)


def drawn(box: np.ndarray) -> np.ndarray:
    """An RGB image with ``box`` filled white on black."""
    image = np.zeros((SIZE, SIZE, 3), np.uint8)
    image[box_mask(box)] = 255
    return image


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


BOX = np.array([[170.0, 96.0, 24.0, 60.0, 35.0]], np.float32)


@pytest.mark.parametrize(
    "matrix",
    [
        rotation_matrix(90.0, (SIZE / 2, SIZE / 2)),
        rotation_matrix(-137.0, (SIZE / 2, SIZE / 2)),
        rotation_matrix(23.0, (SIZE / 2, SIZE / 2), scale=0.8),
        rotation_matrix(211.0, (SIZE / 2, SIZE / 2), scale=1.15),
        flip_matrix(SIZE, SIZE, horizontal=True, vertical=False),
        flip_matrix(SIZE, SIZE, horizontal=False, vertical=True),
        compose(rotation_matrix(71.0, (SIZE / 2, SIZE / 2), 0.9), flip_matrix(SIZE, SIZE, True, True)),
    ],
    ids=["rot90", "rot-137", "rot23-zoom-out", "rot211-zoom-in", "hflip", "vflip", "flips+rot"],
)
def test_box_follows_the_drawn_rectangle(matrix: np.ndarray) -> None:
    moved_image = warp(drawn(BOX[0]), matrix)
    moved_box = transform_boxes(BOX, matrix)[0]
    pixels = moved_image[..., 0] > 127
    assert pixels.sum() > 500
    assert mask_iou(pixels, box_mask(moved_box)) > 0.9


def test_rotation_adds_the_angle_and_flips_negate_it() -> None:
    rot = transform_boxes(BOX, rotation_matrix(30.0, (SIZE / 2, SIZE / 2)))[0]
    assert rot[4] == pytest.approx(65.0, abs=1e-4)
    assert rot[2:4] == pytest.approx(BOX[0, 2:4], abs=1e-4)
    h = transform_boxes(BOX, flip_matrix(SIZE, SIZE, True, False))[0]
    assert h[4] == pytest.approx(-35.0, abs=1e-4)
    assert h[0] == pytest.approx(SIZE - BOX[0, 0]) and h[1] == pytest.approx(BOX[0, 1])
    v = transform_boxes(BOX, flip_matrix(SIZE, SIZE, False, True))[0]
    assert v[4] == pytest.approx(-35.0, abs=1e-4)
    assert v[1] == pytest.approx(SIZE - BOX[0, 1])


def test_transforms_compose_like_their_matrices() -> None:
    centre = (SIZE / 2, SIZE / 2)
    a, b = rotation_matrix(50.0, centre, 1.1), flip_matrix(SIZE, SIZE, True, False)
    one_by_one = transform_boxes(transform_boxes(BOX, b), a)
    at_once = transform_boxes(BOX, compose(a, b))
    np.testing.assert_allclose(one_by_one, at_once, atol=1e-3)
    # hflip then vflip == rotation by 180 degrees about the centre
    both = transform_boxes(
        BOX, compose(flip_matrix(SIZE, SIZE, False, True), flip_matrix(SIZE, SIZE, True, False))
    )
    turned = transform_boxes(BOX, rotation_matrix(180.0, centre))
    np.testing.assert_allclose(both[:, :4], turned[:, :4], atol=1e-3)
    assert (both[0, 4] - turned[0, 4]) % 180 == pytest.approx(0.0, abs=1e-3)
    # four quarter turns are the identity
    quarter = rotation_matrix(90.0, centre)
    back = BOX
    for _ in range(4):
        back = transform_boxes(back, quarter)
    np.testing.assert_allclose(back, BOX, atol=1e-3)


def test_random_augmentation_keeps_labels_on_the_pixels() -> None:
    cfg = AugmentConfig(low_light=0.0, colour=0.0, grayscale=0.0)
    for seed in range(6):
        rng = np.random.default_rng(seed)
        image, boxes = augment(drawn(BOX[0]), BOX, cfg, rng)
        assert boxes.shape == (1, 5)
        assert mask_iou(image[..., 0] > 127, box_mask(boxes[0])) > 0.9


def test_zooming_in_drops_boxes_whose_centre_leaves_the_image() -> None:
    edge = np.array([[250.0, 128.0, 10.0, 20.0, 0.0], [128.0, 128.0, 10.0, 20.0, 0.0]], np.float32)
    matrix = rotation_matrix(0.0, (SIZE / 2, SIZE / 2), scale=1.25)
    cfg = AugmentConfig(
        rotate=False, scale=(1.25, 1.25), hflip=0, vflip=0, colour=0, low_light=0, grayscale=0
    )
    _, kept = augment(drawn(edge[1]), edge, cfg, np.random.default_rng(0))
    np.testing.assert_allclose(kept, transform_boxes(edge[1:], matrix), atol=1e-4)


def test_random_geometry_is_a_similarity_about_the_centre() -> None:
    m = random_geometry((SIZE, SIZE), AugmentConfig(scale=(1.0, 1.0)), np.random.default_rng(3))
    centre = m[:, :2] @ np.array([SIZE / 2, SIZE / 2]) + m[:, 2]
    np.testing.assert_allclose(centre, [SIZE / 2, SIZE / 2], atol=1e-9)
    assert abs(np.linalg.det(m[:, :2])) == pytest.approx(1.0)


def test_low_light_darkens_and_keeps_shape_and_dtype() -> None:
    rng = np.random.default_rng(0)
    image = np.random.default_rng(1).integers(60, 200, size=(64, 64, 3)).astype(np.uint8)
    darker = [simulate_low_light(image, rng) for _ in range(8)]
    assert all(d.shape == image.shape and d.dtype == np.uint8 for d in darker)
    assert np.mean([d.mean() for d in darker]) < image.mean() * 0.8
