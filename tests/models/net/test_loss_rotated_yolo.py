"""The loss (thesis eq. 4): periodicity of the angle term, the ignore band, and that it can fall; the
IoU-aware confidence and several-anchor options."""

from __future__ import annotations

import math

import pytest
import torch

from models.anchors import anchors_for
from models.decode import assign, assign_by_ratio, decode_level, decode_slots, encode, raw_from_targets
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
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.6 * losses[0]


def test_anchor_ratio_assigns_every_anchor_within_the_ratio_and_the_best() -> None:
    anchors = anchors_for(608)
    boxes = torch.tensor([[44.0, 54, 20, 40, 30], [90.0, 80, 240, 230, 0]])
    grids = [(SIZE // s, SIZE // s) for s in STRIDES]
    where, owner = assign_by_ratio(boxes, anchors, STRIDES, grids, 2.0)
    flat = anchors.reshape(-1, 2)
    for i, box in enumerate(boxes):
        rel = box[2:4] / flat
        expected = set(torch.nonzero(torch.maximum(rel, 1 / rel).amax(dim=1) < 2.0).flatten().tolist())
        got = {
            int(lv) * 3 + int(a)
            for lv, a, o in zip(where.level, where.anchor, owner, strict=True)
            if int(o) == i
        }
        best = assign(boxes[i : i + 1], anchors, STRIDES, grids)
        assert got == expected | {int(best.level[0]) * 3 + int(best.anchor[0])}
    # 20x40 fits the three small anchors (sides within 2x), not 52x63; 240x230 the three large ones
    assert where.level[owner == 0].tolist() == [0, 0, 0] and where.level[owner == 1].tolist() == [2, 2, 2]
    for k in range(len(owner)):  # each slot is the cell of its own level holding the centre
        s = STRIDES[int(where.level[k])]
        assert (int(where.gx[k]), int(where.gy[k])) == (
            int(boxes[owner[k], 0] // s),
            int(boxes[owner[k], 1] // s),
        )


def test_decode_slots_is_decode_level_at_those_slots() -> None:
    anchors = anchors_for(608)
    raw = _raw(4)
    boxes = torch.tensor([[44.0, 54, 20, 40, 30], [90.0, 80, 60, 90, -60]])
    where, _ = assign_by_ratio(boxes, anchors, STRIDES, [(r.shape[2], r.shape[3]) for r in raw], 3.0)
    slots = list(zip(where.level.tolist(), where.anchor, where.gy, where.gx, strict=True))
    rows = torch.stack([raw[lv][1, a, gy, gx] for lv, a, gy, gx in slots])
    full = [decode_level(r, anchors[k], STRIDES[k]) for k, r in enumerate(raw)]
    expected = torch.stack([full[lv][1, a, gy, gx, :5] for lv, a, gy, gx in slots])
    torch.testing.assert_close(decode_slots(rows, where, anchors, STRIDES), expected)


def _perfect_raw(boxes: torch.Tensor, anchors: torch.Tensor, shift: float = 0.0) -> list[torch.Tensor]:
    """Raw outputs whose assigned slots decode to ``boxes`` (centres moved ``shift`` px right), all
    confident; everything else confident background."""
    raw = [torch.zeros(1, 3, SIZE // s, SIZE // s, 6) for s in STRIDES]
    for r in raw:
        r[..., 5] = -12.0
    moved = boxes.clone()
    moved[:, 0] += shift
    where = assign(boxes, anchors, STRIDES, [(r.shape[2], r.shape[3]) for r in raw])
    t = raw_from_targets(encode(moved, where, anchors, STRIDES))
    for i in range(len(boxes)):
        raw[int(where.level[i])][0, where.anchor[i], where.gy[i], where.gx[i]] = torch.cat(
            [t[i], torch.tensor([12.0])]
        )
    return raw


def test_iou_conf_target_asks_a_loose_box_for_a_lower_score() -> None:
    anchors = anchors_for(608)
    boxes = torch.tensor([[44.0, 54, 20, 40, 30]])
    one = RotatedYoloLoss(anchors, STRIDES)
    iou = RotatedYoloLoss(anchors, STRIDES, conf_target="iou")
    exact = _perfect_raw(boxes, anchors)
    assert iou(exact, [boxes])[1]["conf_pos"] < 1e-4  # target IoU 1: as the thesis's target
    loose = _perfect_raw(boxes, anchors, shift=3.0)  # still inside the cell: IoU ~0.7
    assert one(loose, [boxes])[1]["conf_pos"] < 1e-4
    assert iou(loose, [boxes])[1]["conf_pos"] > 2.0  # a score near 1 is now wrong for it
    with pytest.raises(ValueError, match="conf_target"):
        RotatedYoloLoss(anchors, STRIDES, conf_target="half")
    with pytest.raises(ValueError, match="anchor_ratio"):
        RotatedYoloLoss(anchors, STRIDES, anchor_ratio=1.0)


def test_anchor_ratio_trains_several_positives_per_box() -> None:
    anchors = anchors_for(608)
    boxes = torch.tensor([[44.0, 54, 20, 40, 30], [90.0, 80, 60, 90, -60]])
    raw = _raw(5)
    _, thesis = RotatedYoloLoss(anchors, STRIDES)(raw, [boxes, boxes[:1]])
    _, several = RotatedYoloLoss(anchors, STRIDES, anchor_ratio=2.0)(raw, [boxes, boxes[:1]])
    grids = [(SIZE // s, SIZE // s) for s in STRIDES]
    per_image = [len(assign_by_ratio(b, anchors, STRIDES, grids, 2.0)[1]) for b in (boxes, boxes[:1])]
    assert thesis["n_pos"] == 3 and several["n_pos"] == sum(per_image) > 3
