"""``TrainingSet`` and ``collate``: letterboxed inputs with boxes in input pixels, deterministic draws."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from models.data.augment import AugmentConfig
from models.data.dataset import TrainingSet, collate, make_loader
from models.errors import DataError


def test_plain_frames_are_letterboxed_like_inference(drawn_dataset: Path) -> None:
    data = TrainingSet([drawn_dataset], 96)
    image, boxes = data[0]
    assert image.shape == (3, 96, 96) and image.dtype == torch.float32
    assert float(image.min()) >= 0.0 and float(image.max()) <= 1.0
    raw = json.loads(drawn_dataset.read_text())
    first = [a["bbox"] for a in raw["annotations"] if a["image_id"] == raw["images"][0]["id"]]
    expected = np.array(first, np.float32)
    expected[:, :4] *= 96 / 128
    np.testing.assert_allclose(boxes.numpy(), expected, atol=1e-4)


def test_non_square_frame_keeps_boxes_on_the_padded_input(tmp_path: Path) -> None:
    image = np.zeros((120, 160, 3), np.uint8)
    image[40:80, 70:90] = 255  # a 20 x 40 box centred at (80, 60)
    cv2.imwrite(str(tmp_path / "a.png"), image)
    doc = {
        "images": [{"id": 1, "file_name": "a.png", "width": 160, "height": 120}],
        "annotations": [{"image_id": 1, "bbox": [80, 60, 20, 40, 0]}],
    }
    (tmp_path / "gt.json").write_text(json.dumps(doc))
    tensor, boxes = TrainingSet([tmp_path / "gt.json"], 64)[0]
    # scale 64/160 = 0.4, vertical padding (64 - 48) / 2 = 8
    np.testing.assert_allclose(boxes.numpy(), [[32.0, 32.0, 8.0, 16.0, 0.0]], atol=1e-4)
    bright = (tensor[0] > 0.5).nonzero()
    assert bright[:, 0].float().mean() == pytest.approx(32.0, abs=1.0)
    assert bright[:, 1].float().mean() == pytest.approx(32.0, abs=1.0)


def test_augmentation_is_a_function_of_seed_epoch_and_index(drawn_dataset: Path) -> None:
    data = TrainingSet([drawn_dataset], 96, augment=AugmentConfig(), seed=7)
    data.set_epoch(2)
    a_image, a_boxes = data[3]
    b_image, b_boxes = data[3]
    torch.testing.assert_close(a_image, b_image)
    torch.testing.assert_close(a_boxes, b_boxes)
    data.set_epoch(3)
    c_image, _ = data[3]
    assert not torch.equal(a_image, c_image)


def test_collate_and_loader_give_images_and_box_lists(drawn_dataset: Path) -> None:
    data = TrainingSet([drawn_dataset], 64, augment=AugmentConfig(), seed=1)
    images, targets = next(iter(make_loader(data, 3, shuffle=True, seed=1, epoch=0)))
    assert images.shape == (3, 3, 64, 64)
    assert len(targets) == 3 and all(t.ndim == 2 and t.shape[1] == 5 for t in targets)
    first = [[b.tolist() for b in t] for _, t in make_loader(data, 4, shuffle=True, seed=1, epoch=0)]
    again = [[b.tolist() for b in t] for _, t in make_loader(data, 4, shuffle=True, seed=1, epoch=0)]
    assert first == again
    single = collate([data[0], data[1]])
    assert single[0].shape == (2, 3, 64, 64)


def test_missing_images_and_sources_are_data_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such file"):
        TrainingSet([tmp_path / "none.json"], 64)
    doc = {"images": [{"id": 1, "file_name": "gone.jpg"}], "annotations": []}
    (tmp_path / "gt.json").write_text(json.dumps(doc))
    with pytest.raises(DataError, match=r"gone\.jpg"):
        TrainingSet([tmp_path / "gt.json"], 64)
