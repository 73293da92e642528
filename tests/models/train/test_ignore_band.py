"""Ignore-only boxes (crowds, ignored or unsure pseudo-labels) from the files through augmentation to
the loss: never positives, and predictions on them are not negatives either."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import torch

from models.anchors import anchors_for
from models.data.augment import AugmentConfig
from models.data.dataset import TrainingSet, read_frames, with_ignored
from models.decode import assign, encode, raw_from_targets
from models.loss import RotatedYoloLoss

STRIDES = (8, 16, 32)


def _dataset(tmp_path: Path) -> Path:
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.jpg"), np.full((200, 200, 3), 90, np.uint8))
    doc = {
        "images": [{"id": "a", "file_name": "images/a.jpg", "width": 200, "height": 200}],
        "annotations": [
            {"id": 1, "image_id": "a", "bbox": [60, 60, 20, 40, 10], "score": 0.9},
            {"id": 2, "image_id": "a", "bbox": [140, 140, 24, 44, -30], "ignore": 1, "score": 0.25},
        ],
        "categories": [{"id": 1, "name": "person"}],
    }
    (tmp_path / "annotations.json").write_text(json.dumps(doc))
    return tmp_path


def test_ignored_annotations_reach_the_training_targets_flagged(tmp_path: Path) -> None:
    _, frames = read_frames(_dataset(tmp_path))
    assert (
        frames[0].boxes.shape == (1, 5)
        and frames[0].ignored is not None
        and frames[0].ignored.shape == (1, 5)
    )
    plain = TrainingSet([tmp_path], 160, augment=None, cache_mb=0)
    _, boxes = plain[0]
    assert boxes.shape == (2, 6) and boxes[:, 5].tolist() == [0.0, 1.0]
    np.testing.assert_allclose(boxes[1, :4].numpy(), np.array([140, 140, 24, 44]) * 0.8, atol=1e-4)
    turned = TrainingSet([tmp_path], 160, augment=AugmentConfig(), seed=3, cache_mb=0)
    _, moved = turned[0]
    assert moved.shape[1] == 6 and set(moved[:, 5].tolist()) <= {0.0, 1.0}
    assert with_ignored(frames[0].boxes, np.zeros((0, 5), np.float32)).shape == (1, 5)


def test_flagged_boxes_are_not_positives_and_shield_their_predictions() -> None:
    anchors = anchors_for(128)
    loss = RotatedYoloLoss(anchors, STRIDES)
    person = torch.tensor([[40.0, 50.0, 20.0, 40.0, 0.0]])
    unsure = torch.tensor([[90.0, 90.0, 24.0, 44.0, 0.0]])
    raw = [torch.zeros(1, 3, 128 // s, 128 // s, 6) for s in STRIDES]
    grid = [(r.shape[2], r.shape[3]) for r in raw]
    where = assign(unsure, anchors, STRIDES, grid)  # make a prediction sit exactly on the unsure box
    raw[int(where.level[0])][0, int(where.anchor[0]), int(where.gy[0]), int(where.gx[0]), :5] = (
        raw_from_targets(encode(unsure, where, anchors, STRIDES))[0]
    )
    _, as_negative = loss(raw, [person])
    flagged = torch.cat([torch.cat([person, unsure]), torch.tensor([[0.0], [1.0]])], dim=1)
    _, shielded = loss(raw, [flagged])
    _, as_person = loss(raw, [torch.cat([person, unsure])])
    assert shielded["n_pos"] == as_negative["n_pos"] == 1 and as_person["n_pos"] == 2
    assert shielded["n_ignored"] > as_negative["n_ignored"]
    assert shielded["conf_neg"] < as_negative["conf_neg"]
