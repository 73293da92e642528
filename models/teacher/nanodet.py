"""NanoDet-g (COCO, 416 input) through ONNX Runtime: upright images in, person boxes out.

The shipped ONNX file (``models/teacher/weights``, made by ``models/teacher/convert.py``) ends at the
three head convolutions; this module does NanoDet's own pre- and post-processing:

- input: ``[B, 416, 416, 3]`` uint8 BGR; the file itself normalises per channel with NanoDet's
  mean/std in BGR order (``convert.py`` put that into the graph). The TensorFlow.js package feeds
  RGB/255, which loses about a third of the accuracy.
- output per stride ``s`` in ``(8, 16, 32)``: ``[B, 124, 416/s, 416/s]``, 80 class logits then
  ``4 x 11`` distance bins (Generalized Focal Loss): the distances from the cell centre
  ``((x + 0.5) s, (y + 0.5) s)`` to the left, top, right and bottom sides are the softmax-weighted
  means of bins ``0..10``, times ``s``.

Only COCO class 0 (person) is decoded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from models.errors import WeightsError
from models.files import file_sha256

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
NANODET_FILE = WEIGHTS_DIR / "nanodet-g-416.onnx"
NANODET_SHA256 = "bd3393b13dfbf9148cce0908b4b459258a6ce898ed0dd05a8e42f48180c05301"
"""Checked on load: a damaged or replaced file is refused."""

INPUT_SIZE = 416
STRIDES = (8, 16, 32)
NUM_CLASSES = 80
REG_BINS = 11
PERSON = 0


@dataclass(frozen=True)
class UprightBoxes:
    """Persons in one ``416 x 416`` input: ``boxes [N, 4]`` ``(x1, y1, x2, y2)`` input pixels, ``scores [N]``."""

    boxes: np.ndarray
    scores: np.ndarray


def _cell_centres() -> list[np.ndarray]:
    """Per stride, ``[(416/s)^2, 2]`` cell centres ``(x, y)`` in input pixels, row-major."""
    out = []
    for s in STRIDES:
        n = INPUT_SIZE // s
        ys, xs = np.mgrid[0:n, 0:n].astype(np.float32)
        out.append(np.stack([(xs.ravel() + 0.5) * s, (ys.ravel() + 0.5) * s], axis=1))
    return out


class NanoDet:
    """The COCO person detector. ``__call__(images)`` runs a batch of ``416 x 416`` BGR images.

    Args:
        path: the ONNX file; the shipped one by default.
        expected_sha256: the file's checksum, checked before loading; ``None``: the recorded one for
            the shipped file, no check for another file.
        threads: ONNX Runtime intra-op threads (``None``: its default, one per core).
        min_score: person score floor for the candidates it returns.
        nms_iou: IoU of the plain (axis-aligned) NMS within each image.
        batch: images per ONNX Runtime call (larger batches were slower on 2 cores: cache).
    """

    def __init__(
        self,
        path: Path = NANODET_FILE,
        *,
        expected_sha256: str | None = None,
        threads: int | None = None,
        min_score: float = 0.2,
        nms_iou: float = 0.6,
        batch: int = 4,
    ) -> None:
        try:
            import onnxruntime as ort
        except ImportError as err:  # pragma: no cover - onnxruntime is a dependency
            raise WeightsError("the teacher needs the onnxruntime package") from err
        if not path.is_file():
            raise WeightsError(f"{path}: no such teacher model file")
        if expected_sha256 is None and path == NANODET_FILE:
            expected_sha256 = NANODET_SHA256
        if expected_sha256 is not None and file_sha256(path) != expected_sha256:
            raise WeightsError(f"{path}: checksum mismatch (damaged or replaced); reinstall the package")
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        if threads:
            options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        # no busy-waiting between calls: spinning threads would take the cores the daemon's decode
        # and encode threads (and the SARM model) need
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.input_name = self.session.get_inputs()[0].name
        self.min_score, self.nms_iou, self.batch = min_score, nms_iou, max(1, batch)
        self._centres = _cell_centres()
        self._bins = np.arange(REG_BINS, dtype=np.float32)

    def raw(self, images: np.ndarray) -> list[np.ndarray]:
        """The three head outputs ``[B, 124, 416/s, 416/s]`` for ``[B, 416, 416, 3]`` uint8 BGR images."""
        if images.ndim != 4 or images.shape[1:] != (INPUT_SIZE, INPUT_SIZE, 3) or images.dtype != np.uint8:
            raise ValueError(
                f"expected [B, {INPUT_SIZE}, {INPUT_SIZE}, 3] uint8 BGR images, got {images.shape}"
            )
        return list(self.session.run(None, {self.input_name: np.ascontiguousarray(images)}))

    def __call__(self, images: np.ndarray) -> list[UprightBoxes]:
        """Persons in each of ``[B, 416, 416, 3]`` uint8 BGR images, after NMS, best first."""
        out: list[UprightBoxes] = []
        for start in range(0, images.shape[0], self.batch):
            heads = self.raw(images[start : start + self.batch])
            out.extend(self._decode([h[i] for h in heads]) for i in range(heads[0].shape[0]))
        return out

    def _decode(self, heads: list[np.ndarray]) -> UprightBoxes:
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
