"""Weighted box fusion of rotated boxes (``models.fusion``): angles on the 180-degree circle, sides
written the same way round, scores lowered for what few passes saw; against a slow reference."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest
import torch

from models import fuse_boxes, rotated_iou
from models.boxes import angle_difference


def _t(rows: Sequence[Sequence[float]]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float64).reshape(-1, 5)


def _s(values: list[float]) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64)


def test_the_same_person_turned_by_180_degrees_fuses_to_one_box_with_its_angle() -> None:
    fused = fuse_boxes(
        [_t([[300, 200, 40, 110, 30]]), _t([[304, 200, 40, 110, 210]])], [_s([0.9]), _s([0.6])]
    )
    assert len(fused) == 1 and int(fused.passes[0]) == 2
    cx, cy, w, h, angle = fused.boxes[0].tolist()
    assert angle == pytest.approx(30.0, abs=1e-9)  # the plain mean, 120, would be across the body
    assert (w, h) == pytest.approx((40.0, 110.0))
    assert cx == pytest.approx(300 + 4 * 0.6 / 1.5) and cy == pytest.approx(200.0)
    assert float(fused.scores[0]) == pytest.approx(0.75)


def test_175_and_5_degrees_fuse_to_0() -> None:
    fused = fuse_boxes([_t([[300, 200, 40, 110, 175]]), _t([[300, 200, 40, 110, 5]])], [_s([0.8]), _s([0.8])])
    assert len(fused) == 1
    assert float(angle_difference(fused.boxes[0, 4], torch.tensor(0.0))) == pytest.approx(0.0, abs=1e-9)


def test_a_box_written_with_its_sides_swapped_fuses_with_its_sides() -> None:
    """``(w, h)`` at 10 degrees and ``(h, w)`` at 100 are one rectangle: no square box out of them."""
    fused = fuse_boxes(
        [_t([[300, 200, 40, 110, 10]]), _t([[300, 200, 110, 40, 104]])], [_s([0.5]), _s([0.5])]
    )
    assert len(fused) == 1
    assert fused.boxes[0, 2:].tolist() == pytest.approx([40.0, 110.0, 12.0])


def test_a_box_seen_in_one_pass_of_three_loses_score() -> None:
    everywhere = [[100, 100, 40, 110, 0]]
    once = [[400, 300, 40, 110, 45]]
    fused = fuse_boxes(
        [_t(everywhere + once), _t(everywhere), _t(everywhere)], [_s([0.6, 0.9]), _s([0.6]), _s([0.9])]
    )
    assert len(fused) == 2
    assert fused.passes.tolist() == [3, 1]
    assert fused.scores.tolist() == pytest.approx([0.7, 0.3])  # 0.9 * 1/3: under the one seen by all
    assert fused.cluster.tolist() == [0, 1, 0, 0]


def test_different_people_stay_apart() -> None:
    """Side by side (rotated IoU 0.33) and far apart: three people, each box its own."""
    a, b, c = [200, 200, 40, 110, 0], [220, 200, 40, 110, 0], [500, 400, 40, 110, 60]
    assert float(rotated_iou(_t([a]), _t([b]))[0, 0]) < 0.55
    fused = fuse_boxes([_t([a, b, c]), _t([a, b, c])], [_s([0.9, 0.8, 0.7]), _s([0.9, 0.8, 0.7])])
    assert len(fused) == 3 and fused.passes.tolist() == [2, 2, 2]
    np.testing.assert_allclose(fused.boxes.numpy(), [a, b, c], atol=1e-9)


def test_no_boxes_in_any_pass_fuse_to_nothing() -> None:
    fused = fuse_boxes([torch.zeros(0, 5), torch.zeros(0, 5)], [torch.zeros(0), torch.zeros(0)])
    assert len(fused) == 0 and fused.boxes.shape == (0, 5)


def _reference(
    passes: list[list[list[float]]], scores: list[list[float]], threshold: float
) -> list[tuple[list[float], float]]:
    """Fusion spelled out box by box: greedy heads by score, each box to the head it overlaps most,
    sides turned to the head's, the doubled angles' mean vector, each pass's best score over passes."""
    boxes = [
        (b, s, p)
        for p, (bs, ss) in enumerate(zip(passes, scores, strict=True))
        for b, s in zip(bs, ss, strict=True)
    ]
    boxes.sort(key=lambda x: -x[1])

    def iou(a: list[float], b: list[float]) -> float:
        return float(rotated_iou(_t([a]), _t([b]))[0, 0])

    heads: list[list[float]] = []
    for box, _, _ in boxes:
        if all(iou(box, h) < threshold for h in heads):
            heads.append(box)
    out = []
    for head in heads:
        members = [(b, s, p) for b, s, p in boxes if max(heads, key=lambda h: iou(b, h)) is head]
        total = sum(s for _, s, _ in members)
        mean = [0.0] * 4
        sin = cos = 0.0
        for b, s, _ in members:
            w, h, offset = b[2], b[3], (b[4] - head[4] + 90.0) % 180.0 - 90.0
            if abs(offset) >= 45.0 and offset != -45.0:
                w, h, offset = h, w, (offset - 90.0 + 90.0) % 180.0 - 90.0
            for k, v in enumerate((b[0], b[1], w, h)):
                mean[k] += s * v / total
            sin += s * math.sin(math.radians(2 * offset))
            cos += s * math.cos(math.radians(2 * offset))
        angle = (head[4] + math.degrees(math.atan2(sin, cos)) / 2 + 90.0) % 180.0 - 90.0
        best = [max((s for _, s, p in members if p == q), default=0.0) for q in range(len(passes))]
        out.append(([*mean, angle], sum(best) / len(passes)))
    return sorted(out, key=lambda x: -x[1])


def test_fusion_matches_a_slow_reference_on_a_random_scene() -> None:
    rng = np.random.default_rng(7)
    people = [
        [
            rng.uniform(100, 900),
            rng.uniform(100, 900),
            rng.uniform(30, 50),
            rng.uniform(80, 130),
            rng.uniform(-90, 90),
        ]
        for _ in range(6)
    ]
    passes, scores = [], []
    for _ in range(3):
        seen = [p for p in people if rng.random() < 0.8]
        boxes = [
            [
                p[0] + rng.normal(0, 3),
                p[1] + rng.normal(0, 3),
                p[2] * rng.uniform(0.9, 1.1),
                p[3] * rng.uniform(0.9, 1.1),
                p[4] + rng.normal(0, 6) + 180 * rng.integers(0, 2),
            ]
            for p in seen
        ]
        passes.append(boxes)
        scores.append(rng.uniform(0.3, 1.0, len(boxes)).tolist())
    fused = fuse_boxes([_t(b) for b in passes], [_s(s) for s in scores], iou_threshold=0.5)
    expected = _reference(passes, scores, 0.5)
    assert len(fused) == len(expected) >= 5
    for (box, score), got_box, got_score in zip(
        expected, fused.boxes.tolist(), fused.scores.tolist(), strict=True
    ):
        assert got_score == pytest.approx(score)
        assert got_box[:4] == pytest.approx(box[:4])
        assert float(
            angle_difference(
                torch.tensor(got_box[4], dtype=torch.float64), torch.tensor(box[4], dtype=torch.float64)
            )
        ) == pytest.approx(0.0, abs=1e-6)
