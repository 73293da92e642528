"""SARM (and the other attention modules) against hand-computed values."""

from __future__ import annotations

import numpy as np
import torch

from models.net import CBAM, SARM, SE
from models.net.fuse import fuse_conv_bn


def _sigmoid(v: float) -> float:
    return 1.0 / (1.0 + np.exp(-v))


def test_net_sarm_matches_hand_computation() -> None:
    x = torch.tensor(
        [[[[1.0, -2.0, 0.5], [3.0, 0.0, -1.0]], [[0.0, 4.0, -0.5], [1.0, 2.0, 2.0]]]]
    )  # [1, C=2, H=2, W=3]
    sarm = SARM(2)
    with torch.no_grad():
        sarm.spatial.weight.zero_()
        sarm.spatial.weight[0, 0, 2, 2] = 1.0  # centre tap on the channel mean
        sarm.spatial.weight[0, 1, 2, 2] = 0.5  # centre tap on the channel max
        sarm.spatial.weight[0, 0, 2, 3] = 0.25  # right-hand neighbour of the mean
        sarm.spatial.bias.fill_(0.1)
        sarm.channel.weight.copy_(torch.tensor([[2.0, 0.0], [1.0, -1.0]]).view(2, 2, 1, 1))
        sarm.channel.bias.copy_(torch.tensor([0.0, -1.0]))
    out = sarm(x)

    xs = x[0].numpy()
    c, h, w = xs.shape
    mean_c = xs.mean(axis=0)
    max_c = xs.max(axis=0)
    gap = xs.mean(axis=(1, 2))  # [C]
    channel = [2.0 * gap[0], gap[0] - gap[1] - 1.0]
    expected = np.zeros_like(xs)
    for i in range(h):
        for j in range(w):
            right = mean_c[i, j + 1] if j + 1 < w else 0.0  # zero padding
            spatial = mean_c[i, j] + 0.5 * max_c[i, j] + 0.25 * right + 0.1
            for k in range(c):
                expected[k, i, j] = xs[k, i, j] * _sigmoid(spatial + channel[k])
    np.testing.assert_allclose(out[0].detach().numpy(), expected, rtol=1e-5, atol=1e-6)


def test_net_attention_modules_keep_shape_and_gate_in_unit_range() -> None:
    torch.manual_seed(0)
    x = torch.rand(2, 16, 5, 7) + 0.1  # positive, so the gate is y / x
    for module in (SARM(16), CBAM(16), SE(16)):
        y = module(x)
        assert y.shape == x.shape
        gate = (y / x).detach()
        assert float(gate.min()) > 0.0 and float(gate.max()) < 1.0


def test_net_batchnorm_folding_keeps_outputs() -> None:
    from models.net import build_model

    torch.manual_seed(0)
    model = build_model("sarm-tiny")
    model.train()
    with torch.no_grad():
        for _ in range(3):  # give the batch norms non-trivial running statistics
            model(torch.rand(2, 3, 64, 64))
    model.eval()
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        expected = model(x)
        fused = fuse_conv_bn(model)(x)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fuse_conv_bn(model).modules())
    for a, b in zip(expected, fused, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)
