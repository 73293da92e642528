"""Building blocks of the SARM rotated-YOLO: the CBL unit and the switchable attention modules.

Every module here maps ``[B, C, H, W]`` float feature maps to a tensor of the shape stated in its
docstring. Attention modules keep the input's shape.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

ATTENTIONS: tuple[str, ...] = ("sarm", "cbam", "se", "none")
"""Names accepted by ``make_attention`` (the thesis's ablation, its table 3.4)."""


class CBL(nn.Sequential):
    """Convolution + batch norm + leaky ReLU (slope 0.1): ``[B, c_in, H, W] -> [B, c_out, H/s, W/s]``.

    ``groups=c_in`` gives a depthwise convolution. The convolution has no bias (batch norm follows).
    """

    def __init__(self, c_in: int, c_out: int, kernel: int = 1, stride: int = 1, groups: int = 1) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, kernel, stride, (kernel - 1) // 2, groups=groups, bias=False),
            nn.BatchNorm2d(c_out),
            nn.LeakyReLU(0.1, inplace=True),
        )


class SARM(nn.Module):
    """Spatial and channel attention in one step (thesis section 3.4.1, fig. 3.3).

    ``y = x * sigmoid(S(x) + C(x))`` where the spatial branch
    ``S(x) = conv5x5([mean_c(x), max_c(x)])`` is ``[B, 1, H, W]`` and the channel branch
    ``C(x) = conv1x1(mean_hw(x))`` is ``[B, C, 1, 1]``; their sum broadcasts to ``[B, C, H, W]``.
    Shape: ``[B, C, H, W] -> [B, C, H, W]``.
    """

    def __init__(self, channels: int, spatial_kernel: int = 5) -> None:
        super().__init__()
        self.spatial = nn.Conv2d(2, 1, spatial_kernel, padding=spatial_kernel // 2, bias=True)
        self.channel = nn.Conv2d(channels, channels, 1, bias=True)

    def forward(self, x: Tensor) -> Tensor:
        pooled = _channel_pool(x)
        spatial = self.spatial(pooled)  # [B, 1, H, W]
        channel = self.channel(x.mean(dim=(2, 3), keepdim=True))  # [B, C, 1, 1]
        return x * torch.sigmoid(spatial + channel)


def _channel_mlp(channels: int, reduction: int) -> nn.Sequential:
    """The shared 1x1 MLP of CBAM and SE: ``channels -> max(channels // reduction, 8) -> channels``."""
    hidden = max(channels // reduction, 8)
    return nn.Sequential(
        nn.Conv2d(channels, hidden, 1, bias=True),
        nn.ReLU(inplace=True),
        nn.Conv2d(hidden, channels, 1, bias=True),
    )


def _channel_pool(x: Tensor) -> Tensor:
    """``[mean_c(x), max_c(x)]``: ``[B, C, H, W] -> [B, 2, H, W]`` (the spatial attentions' input)."""
    return torch.cat([x.mean(dim=1, keepdim=True), x.amax(dim=1, keepdim=True)], dim=1)


class CBAM(nn.Module):
    """CBAM (Woo et al. 2018): channel attention, then spatial attention, one after the other.

    Channel: a shared two-layer MLP (reduction ``r``) over average- and max-pooled features, summed,
    sigmoid. Spatial: 7x7 convolution over ``[mean_c, max_c]``, sigmoid. ``[B,C,H,W] -> [B,C,H,W]``.
    """

    def __init__(self, channels: int, reduction: int = 16, spatial_kernel: int = 7) -> None:
        super().__init__()
        self.mlp = _channel_mlp(channels, reduction)
        self.spatial = nn.Conv2d(2, 1, spatial_kernel, padding=spatial_kernel // 2, bias=True)

    def forward(self, x: Tensor) -> Tensor:
        channel = self.mlp(x.mean(dim=(2, 3), keepdim=True)) + self.mlp(x.amax(dim=(2, 3), keepdim=True))
        x = x * torch.sigmoid(channel)
        pooled = _channel_pool(x)
        return x * torch.sigmoid(self.spatial(pooled))


class SE(nn.Module):
    """Squeeze-and-excitation (Hu et al. 2018): ``x * sigmoid(MLP(mean_hw(x)))``, shape kept."""

    def __init__(self, channels: int, reduction: int = 16) -> None:
        super().__init__()
        self.mlp = _channel_mlp(channels, reduction)

    def forward(self, x: Tensor) -> Tensor:
        return x * torch.sigmoid(self.mlp(x.mean(dim=(2, 3), keepdim=True)))


def make_attention(name: str, channels: int) -> nn.Module:
    """The attention module called ``name`` (one of ``ATTENTIONS``) for ``channels`` channels."""
    if name == "sarm":
        return SARM(channels)
    if name == "cbam":
        return CBAM(channels)
    if name == "se":
        return SE(channels)
    if name == "none":
        return nn.Identity()
    raise ValueError(f"unknown attention {name!r}; expected one of {', '.join(ATTENTIONS)}")


class AttentionResBlock(nn.Module):
    """SARM resblock: ``x + A(CBL3x3(CBL1x1(x)))`` with the 1x1 unit halving the channels.

    ``A`` is the chosen attention (SARM in the thesis). Shape: ``[B, C, H, W] -> [B, C, H, W]``.
    """

    def __init__(self, channels: int, attention: str) -> None:
        super().__init__()
        self.reduce = CBL(channels, channels // 2, 1)
        self.expand = CBL(channels // 2, channels, 3)
        self.attn = make_attention(attention, channels)

    def forward(self, x: Tensor) -> Tensor:
        return x + self.attn(self.expand(self.reduce(x)))
