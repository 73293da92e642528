"""The loss (thesis eq. 4): periodicity of the angle term, the ignore band, and that it can fall."""

from __future__ import annotations

import math

import pytest
import torch

from models.anchors import anchors_for
from models.decode import assign, encode, raw_from_targets
from models.loss import RotatedYoloLoss, periodic_angle_error

STRIDES = (8, 16, 32)
SIZE = 128


def _raw(seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(2, 3, SIZE // s, SIZE // s, 6, generator=g) for s in STRIDES]


def test_loss_angle_error_has_period_pi() -> None:
    pred = torch.linspace(-3.0, 3.0, 101)
    target = torch.full_like(pred, 0.4)
    err = periodic_angle_error(pred, target)
    torch.testing.assert_close(periodic_angle_error(pred + math.pi, target), err, atol=1e-5, rtol=0)
    assert float(err.abs().max()) <= math.pi / 2 + 1e-6
    assert float(periodic_angle_error(torch.tensor(0.4), torch.tensor(0.4))) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("angle_loss", ["smooth_l1", "l1"])
def test_loss_equal_at_angle_and_angle_plus_pi(angle_loss: str) -> None:
    loss = RotatedYoloLoss(anchors_for(608), STRIDES, angle_loss=angle_loss)
    boxes = torch.tensor([[40.0, 50, 20, 40, 30], [90.0, 80, 50, 70, -60]])
    raw = _raw()
    targets = [boxes, boxes[:1]]
    turned = [b.clone() for b in targets]
    for b in turned:
        b[:, 4] += 180.0
    total, info = loss(raw, targets)
    total_t, info_t = loss(raw, turned)
    assert float(total) == pytest.approx(float(total_t), rel=1e-6)
    # and a prediction turned by pi (decoded angle b + pi, still inside [-pi, pi)) costs the same
    where = assign(boxes[:1], loss.anchors, STRIDES, [(r.shape[2], r.shape[3]) for r in raw])
    lv, a, gy, gx = (int(v[0]) for v in (where.level, where.anchor, where.gy, where.gx))
    angles = []
    for b_angle in (-2.5, -2.5 + math.pi):
        raw_b = [r.clone() for r in raw]
        raw_b[lv][1, a, gy, gx, 4] = math.log((b_angle + math.pi) / (math.pi - b_angle))  # logit((b+pi)/2pi)
        angles.append(loss(raw_b, targets)[1]["angle"])
    assert angles[0] == pytest.approx(angles[1], rel=1e-5)
    assert info["n_pos"] == info_t["n_pos"] == 3


def test_loss_perfect_prediction_has_small_box_terms() -> None:
    anchors = anchors_for(608)
    loss = RotatedYoloLoss(anchors, STRIDES)
    boxes = torch.tensor([[44.0, 54, 20, 40, 30], [90.0, 80, 60, 90, -60]])  # centre offsets 0.5, 0.75
    raw = [torch.zeros(1, 3, SIZE // s, SIZE // s, 6) for s in STRIDES]
    for r in raw:
        r[..., 5] = -12.0  # confident background everywhere
    where = assign(boxes, anchors, STRIDES, [(r.shape[2], r.shape[3]) for r in raw])
    t = raw_from_targets(encode(boxes, where, anchors, STRIDES))
    for i in range(len(boxes)):
        raw[int(where.level[i])][0, where.anchor[i], where.gy[i], where.gx[i]] = torch.cat(
            [t[i], torch.tensor([12.0])]
        )
    _, info = loss(raw, [boxes])
    assert info["wh"] < 1e-8 and info["angle"] < 1e-6 and info["conf_pos"] < 1e-4 and info["conf_neg"] < 1e-2
    # the centre BCE has a floor at the targets' entropy; a wrong centre costs more
    raw[int(where.level[0])][0, where.anchor[0], where.gy[0], where.gx[0], 0] += 3.0
    _, worse = loss(raw, [boxes])
    assert worse["xy"] > info["xy"] + 0.1


def test_loss_ignore_band_excludes_good_unassigned_predictions() -> None:
    anchors = anchors_for(608)
    boxes = torch.tensor([[64.0, 64, 30, 40, 0]])
    raw = [torch.zeros(1, 3, SIZE // s, SIZE // s, 6) for s in STRIDES]
    where = assign(boxes, anchors, STRIDES, [(r.shape[2], r.shape[3]) for r in raw])
    t = raw_from_targets(encode(boxes, where, anchors, STRIDES))[0]
    # the same box from another anchor of the assigned level: a near-duplicate, not the positive
    other = (int(where.anchor[0]) + 1) % 3
    lv = int(where.level[0])
    wa, ha = anchors[lv, other].tolist()
    raw[lv][0, other, where.gy[0], where.gx[0], :5] = torch.tensor(
        [t[0], t[1], math.log(30 / wa), math.log(40 / ha), t[4]]
    )
    _, banded = RotatedYoloLoss(anchors, STRIDES, ignore_iou=0.6)(raw, [boxes])
    _, unbanded = RotatedYoloLoss(anchors, STRIDES, ignore_iou=1.01)(raw, [boxes])
    assert banded["n_ignored"] >= 1 and unbanded["n_ignored"] == 0
    assert banded["conf_neg"] < unbanded["conf_neg"]


def test_loss_images_without_people_and_degenerate_boxes() -> None:
    loss = RotatedYoloLoss(anchors_for(608), STRIDES)
    raw = _raw()
    total, info = loss(raw, [torch.zeros(0, 5), torch.tensor([[10.0, 10, 0.5, 20, 0]])])
    assert info["n_pos"] == 0 and info["xy"] == 0.0 and math.isfinite(float(total))
    with pytest.raises(ValueError, match="batch of 2"):
        loss(raw, [torch.zeros(0, 5)])


def test_loss_gradient_step_lowers_the_loss() -> None:
    from models.net import build_model

    torch.manual_seed(0)
    model = build_model("sarm-tiny")
    loss_fn = RotatedYoloLoss(model.anchors, model.strides)
    x = torch.rand(2, 3, 128, 128)
    targets = [torch.tensor([[40.0, 50, 20, 40, 30]]), torch.tensor([[90.0, 80, 40, 60, -60]])]
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(20):
        loss, _ = loss_fn(model(x), targets)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss))
    assert losses[-1] < 0.6 * losses[0]
