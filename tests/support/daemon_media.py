"""Test media for the daemon's tests: small H.264 clips (PyAV), image folders, a tiny real detector.

Import from a test folder's conftest after putting ``tests/support`` on ``sys.path``.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
from children import free_port  # noqa: F401 (dm.free_port)


def moving_frame(i: int, width: int, height: int) -> np.ndarray:
    """``[H, W, 3]`` uint8 BGR: a grey disc with two blobs that move with ``i`` (deterministic)."""
    image = np.zeros((height, width, 3), dtype=np.uint8)
    cv2.circle(image, (width // 2, height // 2), min(width, height) // 2 - 2, (90, 90, 90), -1)
    for k, colour in enumerate(((40, 40, 200), (200, 120, 40))):
        x = int(width * (0.25 + 0.5 * ((i * (k + 1) * 7) % 100) / 100))
        y = int(height * (0.3 + 0.4 * k))
        cv2.ellipse(image, (x, y), (width // 16, height // 8), 30 * k, 0, 360, colour, -1)
    cv2.putText(image, str(i), (8, height - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
    return image


def make_clip(
    path: Path, *, frames: int = 30, width: int = 320, height: int = 320, fps: int = 15, gop: int = 15
) -> Path:
    """Write an H.264 MP4 of ``moving_frame`` images at ``fps``; returns ``path``."""
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=Fraction(fps))
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.options = {"preset": "ultrafast", "g": str(gop), "bf": "0"}
        for i in range(frames):
            frame = av.VideoFrame.from_ndarray(moving_frame(i, width, height), format="bgr24")
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)
    return path


def make_images(folder: Path, *, frames: int = 5, width: int = 200, height: int = 200) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(frames):
        cv2.imwrite(str(folder / f"frame_{i:04d}.jpg"), moving_frame(i, width, height))
    return folder


def make_tiny_weights(path: Path, *, input_size: int = 128, conf_threshold: float = 0.3) -> Path:
    """A randomly initialised ``sarm-tiny`` saved with ``models.weights.save_weights`` (boxes arbitrary)."""
    import torch

    from models.net import build_model
    from models.weights import WeightsMeta, save_weights

    torch.manual_seed(0)
    model = build_model("sarm-tiny", input_size=input_size)
    save_weights(path, model, WeightsMeta.for_model(model, conf_threshold=conf_threshold))
    return path


def make_constant_weights(
    path: Path, *, input_size: int = 128, level: int = 2, score: float | None = None
) -> Path:
    """``sarm-tiny`` whose heads ignore the image: one confident box per cell of ``level`` (anchor 0).

    Every frame gives the same boxes, a grid of upright anchor-sized boxes at the cell centres of
    that level (stride 8, 16 or 32 input pixels), scaled to the frame: a real detector with a known,
    non-zero count for tests of the pipeline's mechanics (batching, ROI, history). ``score`` in
    ``(0, 1)``: the boxes' score (default about 0.998; 0: no box at all); the weights' counting
    threshold is 0.5.
    """
    import math

    import torch

    logit = 6.0 if score is None else -20.0 if score <= 0 else math.log(score / (1.0 - score))

    from models.net import build_model
    from models.weights import WeightsMeta, save_weights

    torch.manual_seed(0)
    model = build_model("sarm-tiny", input_size=input_size)
    with torch.no_grad():
        for k, head in enumerate(model.heads):
            head.conv.weight.zero_()
            bias = head.conv.bias.view(head.n_anchors, 6)
            bias.zero_()
            bias[:, 5] = -20.0
            if k == level:
                bias[0, 5] = logit
    save_weights(path, model, WeightsMeta.for_model(model, conf_threshold=0.5))
    return path


def clip_and_weights(root: Path, *, frames: int) -> dict[str, Path]:
    """``{"clip": a moving-pattern MP4 of ``frames`` frames, "weights": constant-detector weights}``
    in ``root``."""
    return {
        "clip": make_clip(root / "clip.mp4", frames=frames),
        "weights": make_constant_weights(root / "constant.pt"),
    }
