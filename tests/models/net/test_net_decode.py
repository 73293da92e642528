"""Equation 2: decode of hand-made raw outputs, and the encode/decode round trip."""

from __future__ import annotations

import math

import pytest
import torch

from models.anchors import anchors_for
from models.boxes import angle_difference
from models.decode import assign, decode_outputs, encode, raw_from_targets

STRIDES = (8, 16, 32)


def _zeros(size: int, batch: int = 1) -> list[torch.Tensor]:
    return [torch.zeros(batch, 3, size // s, size // s, 6) for s in STRIDES]


def test_net_decode_equation_2_by_hand() -> None:
    anchors = anchors_for(608)
    raw = _zeros(64)
    raw[1][0, 2, 3, 1] = torch.tensor([0.0, math.log(3.0), math.log(2.0), 0.0, 0.0, 2.0])
    out = decode_outputs(raw, anchors, STRIDES)
    assert out.shape == (1, 3 * (8 * 8 + 4 * 4 + 2 * 2), 6)
    # level 1 starts after 3*8*8 rows; anchor 2, row 3, column 1 of a 4x4 grid
    row = out[0, 3 * 64 + 2 * 16 + 3 * 4 + 1]
    wa, ha = anchors[1, 2].tolist()
    expected = [(0.5 + 1) * 16, (0.75 + 3) * 16, 2 * wa, ha, 0.0, 1 / (1 + math.exp(-2.0))]
    torch.testing.assert_close(row, torch.tensor(expected), rtol=1e-5, atol=1e-4)
    # t_angle -> sigmoid * 2pi - pi radians: sigmoid = 0.75 gives +pi/2, i.e. -90 deg after normalising
    raw[0][0, 0, 0, 0, 4] = math.log(3.0)
    angle = decode_outputs(raw, anchors, STRIDES)[0, 0, 4]
    assert float(angle) == pytest.approx(-90.0, abs=1e-3)


def test_net_encode_decode_round_trip() -> None:
    torch.manual_seed(0)
    size = 256
    anchors = anchors_for(608)
    n = 40
    boxes = torch.stack(
        [
            torch.rand(n) * size,
            torch.rand(n) * size,
            torch.rand(n) * 150 + 8,
            torch.rand(n) * 200 + 8,
            torch.rand(n) * 360 - 180,
        ],
        dim=1,
    )
    grids = [(size // s, size // s) for s in STRIDES]
    where = assign(boxes, anchors, STRIDES, grids)
    targets = encode(boxes, where, anchors, STRIDES)
    t = raw_from_targets(targets)
    for i in range(n):
        raw = _zeros(size)
        raw[int(where.level[i])][0, where.anchor[i], where.gy[i], where.gx[i], :5] = t[i]
        level, a, gy, gx = (int(v[i]) for v in (where.level, where.anchor, where.gy, where.gx))
        offset = sum(3 * h * w for h, w in grids[:level]) + (a * grids[level][0] + gy) * grids[level][1] + gx
        row = decode_outputs(raw, anchors, STRIDES)[0, offset]
        torch.testing.assert_close(row[:4], boxes[i, :4], rtol=1e-4, atol=1e-3)
        assert abs(float(angle_difference(row[4], boxes[i, 4]))) < 1e-3


def test_net_assignment_by_shape_picks_the_level() -> None:
    anchors = anchors_for(608)
    boxes = torch.tensor([[100.0, 100, 18, 23, 0], [300.0, 300, 66, 92, 45], [400.0, 200, 237, 227, 0]])
    where = assign(boxes, anchors, STRIDES, [(76, 76), (38, 38), (19, 19)])
    assert where.level.tolist() == [0, 1, 2]
    assert where.anchor.tolist() == [0, 1, 2]
    assert where.gx.tolist() == [12, 18, 12] and where.gy.tolist() == [12, 18, 6]
