"""Frames -> network input: letterboxing to a square, the fisheye disc mask, and tensor conversion.

The trainer and the detector share these, so boxes map the same way in both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import cv2
import numpy as np
import torch

BoxesT = TypeVar("BoxesT", np.ndarray, torch.Tensor)


@dataclass(frozen=True)
class Letterbox:
    """How a ``src_width x src_height`` frame was placed into the ``size x size`` input.

    ``input = original * scale + (pad_x, pad_y)``; sides scale by ``scale``; angles are unchanged.
    """

    scale: float
    pad_x: int
    pad_y: int
    size: int
    src_width: int = 0
    src_height: int = 0

    @staticmethod
    def fit(width: int, height: int, size: int) -> Letterbox:
        """The letterbox that fits a ``width x height`` frame, centred, into a ``size`` square."""
        scale = size / max(width, height)
        new_w, new_h = round(width * scale), round(height * scale)
        return Letterbox(scale, (size - new_w) // 2, (size - new_h) // 2, size, width, height)

    @property
    def resized(self) -> tuple[int, int]:
        """``(width, height)`` of the frame once scaled, before padding."""
        return round(self.src_width * self.scale), round(self.src_height * self.scale)

    @property
    def centre(self) -> tuple[float, float]:
        """The frame's centre in network-input pixels (the fisheye disc's centre)."""
        w, h = self.resized
        return self.pad_x + w / 2, self.pad_y + h / 2

    @property
    def disc_radius(self) -> float:
        """Radius of the frame's inscribed circle in network-input pixels."""
        return min(self.resized) / 2

    def to_input(self, boxes: BoxesT) -> BoxesT:
        """``[N, 5]`` boxes in original pixels -> network-input pixels (a new array/tensor)."""
        out = (
            boxes.clone() if isinstance(boxes, torch.Tensor) else np.array(boxes, dtype=np.float32, copy=True)
        )
        out[:, 0] = boxes[:, 0] * self.scale + self.pad_x
        out[:, 1] = boxes[:, 1] * self.scale + self.pad_y
        out[:, 2:4] = boxes[:, 2:4] * self.scale
        return out

    def to_original(self, boxes: BoxesT) -> BoxesT:
        """``[N, 5]`` boxes in network-input pixels -> original pixels (a new array/tensor)."""
        out = (
            boxes.clone() if isinstance(boxes, torch.Tensor) else np.array(boxes, dtype=np.float32, copy=True)
        )
        out[:, 0] = (boxes[:, 0] - self.pad_x) / self.scale
        out[:, 1] = (boxes[:, 1] - self.pad_y) / self.scale
        out[:, 2:4] = boxes[:, 2:4] / self.scale
        return out


def letterbox(frame_bgr: np.ndarray, size: int, *, pad_value: int = 0) -> tuple[np.ndarray, Letterbox]:
    """Scale a BGR ``[H, W, 3]`` uint8 frame to fit a ``size`` square, keeping its aspect, centred.

    Returns the RGB ``[size, size, 3]`` uint8 input (padding ``pad_value``, black by default like the
    area outside a fisheye disc) and the ``Letterbox`` that maps boxes both ways.
    """
    if frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
        raise ValueError(f"expected a [H, W, 3] BGR frame, got shape {frame_bgr.shape}")
    h, w = frame_bgr.shape[:2]
    box = Letterbox.fit(w, h, size)
    new_w, new_h = box.resized
    resized = _resize(frame_bgr, new_w, new_h)
    out = np.full((size, size, 3), pad_value, dtype=np.uint8)
    cv2.cvtColor(
        resized, cv2.COLOR_BGR2RGB, dst=out[box.pad_y : box.pad_y + new_h, box.pad_x : box.pad_x + new_w]
    )
    return out, box


def _resize(image: np.ndarray, new_w: int, new_h: int) -> np.ndarray:
    """Resize with little aliasing, fast: exact 2x2 box-filter halvings (OpenCV's fast INTER_AREA
    path) while the image is at least twice the target, then one bilinear step (area if odd-sized)."""
    h, w = image.shape[:2]
    if (w, h) == (new_w, new_h):
        return image
    while w >= 2 * new_w and h >= 2 * new_h and w % 2 == 0 and h % 2 == 0:
        w, h = w // 2, h // 2
        image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    if (w, h) == (new_w, new_h):
        return image
    shrinking_a_lot = w >= 2 * new_w or h >= 2 * new_h
    interp = cv2.INTER_AREA if shrinking_a_lot else cv2.INTER_LINEAR
    return cv2.resize(image, (new_w, new_h), interpolation=interp)


def disc_mask(box: Letterbox) -> np.ndarray:
    """``[size, size]`` bool: inside the circle inscribed in the original frame, in input pixels."""
    new_w, new_h = box.resized
    cx, cy = box.pad_x + new_w / 2, box.pad_y + new_h / 2
    radius = min(new_w, new_h) / 2
    yy, xx = np.mgrid[0 : box.size, 0 : box.size]
    return (xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2 <= radius**2


def to_tensor(images: np.ndarray | list[np.ndarray]) -> torch.Tensor:
    """RGB uint8 ``[S, S, 3]``, ``[B, S, S, 3]`` or a list of ``[S, S, 3]`` -> float32 ``[B, 3, S, S]``
    in ``[0, 1]``, in channels-last memory layout (free: it is the arrays' own layout).
    """
    batch = np.stack(images) if isinstance(images, list) else images
    if batch.ndim == 3:
        batch = batch[None]
    return torch.from_numpy(np.ascontiguousarray(batch)).permute(0, 3, 1, 2).float().div_(255.0)
