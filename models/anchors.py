"""Anchor boxes: 9 ``(w, h)`` pairs in network-input pixels, 3 per level (strides 8, 16, 32).

People in overhead fisheye images are longer along the body (``h``) than across the shoulders
(``w``), except straight below the camera. These are RAPiD's anchors (Duan et al. 2020), fitted to
COCO/CEPDOF people at a 608x608 input; ``anchors_for(size)`` rescales them for another nominal size.
"""

from __future__ import annotations

import torch

REFERENCE_SIZE = 608
"""The input size at which ``DEFAULT_ANCHORS`` were fitted."""

DEFAULT_ANCHORS: tuple[tuple[tuple[float, float], ...], ...] = (
    ((18.0, 23.0), (28.0, 36.0), (37.0, 49.0)),  # P1, stride 8: small people
    ((52.0, 63.0), (66.0, 92.0), (92.0, 116.0)),  # P2, stride 16: medium
    ((127.0, 137.0), (156.0, 195.0), (237.0, 227.0)),  # P3, stride 32: large
)

STRIDES: tuple[int, int, int] = (8, 16, 32)


def anchors_for(input_size: int = REFERENCE_SIZE) -> torch.Tensor:
    """``[3, 3, 2]`` anchors ``(w, h)`` in pixels for a network whose nominal input is ``input_size``."""
    return torch.tensor(DEFAULT_ANCHORS, dtype=torch.float32) * (input_size / REFERENCE_SIZE)


def shape_iou(wh_a: torch.Tensor, wh_b: torch.Tensor) -> torch.Tensor:
    """IoU of centred, upright boxes from their sizes: ``[N, 2]``, ``[M, 2]`` -> ``[N, M]``."""
    inter = torch.minimum(wh_a[:, None, 0], wh_b[None, :, 0]) * torch.minimum(
        wh_a[:, None, 1], wh_b[None, :, 1]
    )
    union = wh_a[:, None].prod(-1) + wh_b[None, :].prod(-1) - inter
    return inter / union.clamp(min=1e-9)
