"""NanoDet-g (COCO, trained at 416) through ONNX Runtime: upright images in, person boxes out.

The shipped ONNX file (``models/teacher/weights``, made by ``models/teacher/convert.py``) ends at the
three head convolutions; this module does NanoDet's own pre- and post-processing:

- input: ``[B, H, W, 3]`` uint8 BGR, ``H`` and ``W`` multiples of 32 (416 x 416 by default; the file
  names the axes, and a ``NanoDet`` fixes them to its ``input_shape``); the file itself normalises
  per channel with NanoDet's mean/std in BGR order (``convert.py`` put that into the graph). The
  TensorFlow.js package feeds RGB/255, which loses about a third of the accuracy.
- output per stride ``s`` in ``(8, 16, 32)``: ``[B, 124, H/s, W/s]``, 80 class logits then
  ``4 x 11`` distance bins (Generalized Focal Loss): the distances from the cell centre
  ``((x + 0.5) s, (y + 0.5) s)`` to the left, top, right and bottom sides are the softmax-weighted
  means of bins ``0..10``, times ``s``.

Only COCO class 0 (person) is decoded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from models.errors import WeightsError
from models.files import file_sha256

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
NANODET_FILE = WEIGHTS_DIR / "nanodet-g-416.onnx"
NANODET_SHA256 = "ee42406ed97c1902b41565a1c87c0b67c5c823f4add381b5ad75103c09453647"
"""Checked on load: a damaged or replaced file is refused. (The file before 22 Dec 2026, the same
weights and graph with its image axes fixed at 416, was ``bd3393b1...``.)"""

INPUT_SIZE = 416
STRIDES = (8, 16, 32)
NUM_CLASSES = 80
REG_BINS = 11
PERSON = 0
IMAGE_AXES = ("height", "width")
"""The names of the input's image axes (height, width) in the ONNX file (``convert.name_image_axes``)."""


@dataclass(frozen=True)
class UprightBoxes:
    """Persons in one input image: ``boxes [N, 4]`` ``(x1, y1, x2, y2)`` input pixels, ``scores [N]``."""

    boxes: np.ndarray
    scores: np.ndarray


def _cell_centres(height: int = INPUT_SIZE, width: int = INPUT_SIZE) -> list[np.ndarray]:
    """Per stride, ``[(height/s) * (width/s), 2]`` cell centres ``(x, y)`` in input pixels, row-major."""
    out = []
    for s in STRIDES:
        ys, xs = np.mgrid[0 : height // s, 0 : width // s].astype(np.float32)
        out.append(np.stack([(xs.ravel() + 0.5) * s, (ys.ravel() + 0.5) * s], axis=1))
    return out


class NanoDet:
    """The COCO person detector. ``__call__(images)`` runs a batch of ``height x width`` BGR images.

    Args:
        path: the ONNX file; the shipped one by default.
        expected_sha256: the file's checksum, checked before loading; ``None``: the recorded one for
            the shipped file, no check for another file.
        threads: ONNX Runtime intra-op threads (``None``: its default, one per core).
        min_score: person score floor for the candidates it returns.
        nms_iou: IoU of the plain (axis-aligned) NMS within each image.
        batch: images per ONNX Runtime call (0: all the images of a call in one).
        input_shape: ``(height, width)`` of the images in pixels, multiples of 32 (the network is
            fully convolutional; it was trained at 416 x 416).
    """

    def __init__(
        self,
        path: Path = NANODET_FILE,
        *,
        expected_sha256: str | None = None,
        threads: int | None = None,
        min_score: float = 0.2,
        nms_iou: float = 0.6,
        batch: int = 1,
        input_shape: tuple[int, int] = (INPUT_SIZE, INPUT_SIZE),
    ) -> None:
        if batch < 0:
            raise ValueError(f"batch must be at least 0, got {batch}")
        if any(n <= 0 or n % STRIDES[-1] for n in input_shape):
            raise ValueError(f"input_shape must be positive multiples of {STRIDES[-1]}, got {input_shape}")
        if not path.is_file():
            raise WeightsError(f"{path}: no such teacher model file")
        if expected_sha256 is None and path == NANODET_FILE:
            expected_sha256 = NANODET_SHA256
        if expected_sha256 is not None and file_sha256(path) != expected_sha256:
            raise WeightsError(f"{path}: checksum mismatch (damaged or replaced); reinstall the package")
        self.input_shape = (int(input_shape[0]), int(input_shape[1]))
        self.session = _session(path, threads, self.input_shape)
        image = self.session.get_inputs()[0]
        if list(image.shape[1:3]) != list(self.input_shape):
            raise WeightsError(
                f"{path}: its input is {image.shape[1]} x {image.shape[2]}, not {self.input_shape[0]} x "
                f"{self.input_shape[1]} (a file whose image axes are not named {IMAGE_AXES})"
            )
        self.input_name = image.name
        self.min_score, self.nms_iou, self.batch = min_score, nms_iou, batch
        self._centres = _cell_centres(*self.input_shape)
        self._bins = np.arange(REG_BINS, dtype=np.float32)

    def raw(self, images: np.ndarray) -> list[np.ndarray]:
        """The three head outputs ``[B, 124, height/s, width/s]`` for ``[B, height, width, 3]`` uint8
        BGR images."""
        if images.ndim != 4 or images.shape[1:] != (*self.input_shape, 3) or images.dtype != np.uint8:
            h, w = self.input_shape
            raise ValueError(f"expected [B, {h}, {w}, 3] uint8 BGR images, got {images.shape}")
        return list(self.session.run(None, {self.input_name: np.ascontiguousarray(images)}))

    def __call__(self, images: np.ndarray) -> list[UprightBoxes]:
        """Persons in each of ``[B, height, width, 3]`` uint8 BGR images, after NMS, best first."""
        out: list[UprightBoxes] = []
        step = self.batch or max(1, images.shape[0])
        for start in range(0, images.shape[0], step):
            heads = self.raw(images[start : start + step])
            out.extend(self._decode([h[i] for h in heads]) for i in range(heads[0].shape[0]))
        return out

    def _decode(self, heads: list[np.ndarray]) -> UprightBoxes:
        """One image's persons from its three ``[124, H/s, W/s]`` head outputs, after plain NMS."""
        boxes, scores = [], []
        for head, centres, stride in zip(heads, self._centres, STRIDES, strict=True):
            flat = head.reshape(head.shape[0], -1)  # [124, HW]
            logit = flat[PERSON]
            keep = np.flatnonzero(logit >= _logit(self.min_score))
            if keep.size == 0:
                continue
            reg = flat[NUM_CLASSES:, keep].reshape(4, REG_BINS, keep.size)
            reg = np.exp(reg - reg.max(axis=1, keepdims=True))
            dist = (reg * self._bins[None, :, None]).sum(axis=1) / reg.sum(axis=1) * stride  # [4, K]
            c = centres[keep]
            boxes.append(
                np.stack([c[:, 0] - dist[0], c[:, 1] - dist[1], c[:, 0] + dist[2], c[:, 1] + dist[3]], 1)
            )
            scores.append(1.0 / (1.0 + np.exp(-logit[keep])))
        if not boxes:
            return UprightBoxes(np.zeros((0, 4), np.float32), np.zeros(0, np.float32))
        xyxy, score = np.concatenate(boxes).astype(np.float32), np.concatenate(scores).astype(np.float32)
        xywh = np.concatenate([xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]], axis=1)
        keep = np.asarray(cv2.dnn.NMSBoxes(xywh.tolist(), score.tolist(), self.min_score, self.nms_iou), int)
        keep = keep.reshape(-1)
        return UprightBoxes(xyxy[keep], score[keep])


def _logit(p: float) -> float:
    p = min(max(p, 1e-6), 1 - 1e-6)
    return float(np.log(p / (1 - p)))


def _session(path: Path, threads: int | None, input_shape: tuple[int, int]) -> Any:
    """An ONNX Runtime CPU session for the file, its image axes fixed to ``input_shape`` (height,
    width): graph optimisations on, ``threads`` intra-op threads, no spinning."""
    try:
        import onnxruntime as ort
    except ImportError as err:  # pragma: no cover - onnxruntime is a dependency
        raise WeightsError("the teacher needs the onnxruntime package") from err
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    # no busy-waiting between calls: spinning threads would take the cores the daemon's decode
    # and encode threads (and the SARM model) need
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    for name, size in zip(IMAGE_AXES, input_shape, strict=True):
        options.add_free_dimension_override_by_name(name, size)
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
