"""``models.box_merge``: kept boxes refitted to the candidates ONMS suppressed, counts untouched."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models.box_merge import merge_boxes
from models.boxes import angle_difference
from models.detector import Detector
from models.iou import rotated_iou
from models.net import build_model
from models.nms import onms


def test_merge_is_the_score_times_iou_weighted_mean_of_the_cluster() -> None:
    boxes = torch.tensor(
        [[100.0, 100, 20, 50, 10], [104.0, 101, 22, 48, 14], [97.0, 99, 18, 52, 8], [300.0, 300, 20, 50, 0]],
        dtype=torch.float64,
    )
    scores = torch.tensor([0.9, 0.6, 0.3, 0.8], dtype=torch.float64)
    keep = onms(boxes, scores, 0.45)
    assert keep.tolist() == [0, 3]
    merged = merge_boxes(boxes, scores, keep, 0.45)
    iou = rotated_iou(boxes[:1], boxes[:3])[0]
    w = scores[:3] * iou  # the kept box's own weight is its score (IoU 1)
    torch.testing.assert_close(merged[0, :4], (w[:, None] * boxes[:3, :4]).sum(0) / w.sum())
    assert 8.0 < float(merged[0, 4]) < 14.0
    torch.testing.assert_close(merged[1], boxes[3])  # alone in its cluster: unchanged


def test_merge_averages_angles_across_the_180_degree_wrap() -> None:
    boxes = torch.tensor([[50.0, 50, 16, 60, 88], [50.0, 50, 16, 60, -88]])
    merged = merge_boxes(boxes, torch.tensor([0.9, 0.9]), torch.tensor([0]), 0.45)
    turned = float(angle_difference(merged[0, 4], torch.tensor(88.0)))
    assert 1.0 < turned < 2.0  # between 88 and 92 (= -88), nearer the kept box; not 0 degrees
    assert merged.dtype == boxes.dtype


def test_merge_ignores_candidates_under_the_threshold_and_joins_each_to_its_closest_box() -> None:
    boxes = torch.tensor([[100.0, 100, 20, 50, 0], [100.0, 150, 20, 50, 0], [100.0, 128, 20, 50, 0]])
    scores = torch.tensor([0.9, 0.8, 0.7])
    keep = torch.tensor([0, 1])  # the third overlaps both only a little (IoU ~0.3)
    assert float(rotated_iou(boxes[2:], boxes[:2]).max()) < 0.45
    torch.testing.assert_close(merge_boxes(boxes, scores, keep, 0.45), boxes[:2])
    near_first = boxes.clone()
    near_first[2, 1] = 106.0  # now close to the first kept box only
    merged = merge_boxes(near_first, scores, keep, 0.45)
    assert 100.0 < float(merged[0, 1]) < 106.0
    torch.testing.assert_close(merged[1], near_first[1])
    assert merge_boxes(boxes, scores, torch.zeros(0, dtype=torch.long), 0.45).shape == (0, 5)


@pytest.mark.parametrize("seed", [0, 1])
def test_detector_with_merging_keeps_the_count_and_scores_and_moves_boxes(seed: int) -> None:
    torch.manual_seed(seed)
    model = build_model("sarm-tiny").eval()
    frame = np.random.default_rng(seed).integers(0, 255, (160, 160, 3), dtype=np.uint8)
    plain = Detector.from_model(model, input_size=128, conf_threshold=0.0, nms_threshold=0.3, box_merge=False)
    merged = Detector.from_model(model, input_size=128, conf_threshold=0.0, nms_threshold=0.3)
    a, b = plain.detect(frame), merged.detect(frame)
    assert len(a) == len(b) > 0
    np.testing.assert_array_equal(a.scores, b.scores)
    assert not np.allclose(a.boxes, b.boxes)  # random weights give many overlapping candidates
    # each merged box stays near its own ONMS box (a refit, not a different person)
    ious = rotated_iou(torch.from_numpy(a.boxes).double(), torch.from_numpy(b.boxes).double()).diagonal()
    assert float(ious.min()) > 0.3
