"""Validation during and after training: detections on a held-out set, evaluated with the project's
CEPDOF-protocol evaluator, and the counting threshold that minimises the count error.

Detections are produced the way ``models.detector`` does it: letterbox, forward, decode, a low score
floor, ONMS, boxes mapped back to original pixels. AP is computed on all of them; the count at a
threshold ``t`` is the number of ONMS survivors with ``score >= t`` (thresholding after ONMS gives
the same boxes as before it: a suppressed box is always outscored by its suppressor).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from models.box_merge import suppress
from models.data.dataset import read_frames, read_image
from models.data.formats import Dataset, DetectionRecord, ImageId
from models.decode import decode_outputs
from models.eval import EvalResult, evaluate
from models.preprocess import Letterbox, letterbox, to_tensor

CONF_GRID: tuple[float, ...] = tuple(round(float(t), 3) for t in np.arange(0.05, 0.951, 0.025))
"""Counting thresholds tried when choosing the one with the smallest count MAE."""


@dataclass
class ValidationSet:
    """A ground-truth dataset with its frames letterboxed once (``[S, S, 3]`` uint8 RGB each)."""

    dataset: Dataset
    image_ids: list[ImageId]
    inputs: list[np.ndarray]
    boxes: list[Letterbox]
    input_size: int

    @staticmethod
    def load(source: str | os.PathLike[str], input_size: int, limit: int | None = None) -> ValidationSet:
        """Read ``source`` (``read_frames``) and letterbox its first ``limit`` frames (all if None)."""
        dataset, frames = read_frames(source)
        if limit is not None and limit < len(frames):
            frames = frames[:limit]
            keep = {f.image_id for f in frames}
            dataset = Dataset(
                [im for im in dataset.images if im.id in keep],
                {k: v for k, v in dataset.annotations_by_image.items() if k in keep},
                dataset.source_path,
            )
        inputs, boxes = [], []
        for frame in frames:
            image, lb = letterbox(read_image(frame.path), input_size)
            inputs.append(image)
            boxes.append(lb)
        return ValidationSet(dataset, [f.image_id for f in frames], inputs, boxes, input_size)


@dataclass
class Validation:
    """Result of ``validate``: the evaluation at the chosen counting threshold ``conf``."""

    result: EvalResult
    conf: float
    count_mae_by_conf: dict[float, float] = field(default_factory=dict)
    detections: list[DetectionRecord] = field(default_factory=list)

    @property
    def ap50(self) -> float:
        return float(self.result.ap50 or 0.0)


@torch.inference_mode()
def predict(
    model: nn.Module,
    data: ValidationSet,
    *,
    device: torch.device | str = "cpu",
    batch_size: int = 8,
    score_floor: float = 0.01,
    nms_iou: float = 0.45,
    max_candidates: int = 1000,
    box_merge: bool = True,
    radial_angles: bool = True,
) -> list[DetectionRecord]:
    """Detections (original pixels, after ONMS and, with ``box_merge``, ``models.box_merge``) of
    ``model`` on every frame of ``data``, as ``Detector`` makes them."""
    was_training = model.training
    model.eval()
    records: list[DetectionRecord] = []
    try:
        for start in range(0, len(data.inputs), batch_size):
            batch = to_tensor(data.inputs[start : start + batch_size]).to(device)
            raw = model(batch)
            anchors, strides = model.anchors, model.strides
            assert isinstance(anchors, torch.Tensor) and isinstance(strides, tuple)
            decoded = decode_outputs(raw, anchors, strides).float().cpu()  # [B, N, 6]
            for j, rows in enumerate(decoded):
                rows = suppress(
                    rows,
                    min_score=score_floor,
                    max_candidates=max_candidates,
                    iou_threshold=nms_iou,
                    merge=box_merge,
                    radial=data.boxes[start + j] if radial_angles else None,
                )
                boxes = data.boxes[start + j].to_original(rows[:, :5]).numpy().astype(np.float64)
                image_id = data.image_ids[start + j]
                records.extend(
                    DetectionRecord(image_id, box, float(score))
                    for box, score in zip(boxes, rows[:, 5].tolist(), strict=True)
                )
    finally:
        model.train(was_training)
    return records


def count_mae_by_threshold(
    data: ValidationSet, detections: Sequence[DetectionRecord], thresholds: Sequence[float] = CONF_GRID
) -> dict[float, float]:
    """Mean absolute count error over the frames for each counting threshold."""
    truth = np.array(
        [
            sum(1 for a in data.dataset.annotations_by_image[i] if not (a.iscrowd or a.ignore))
            for i in data.image_ids
        ],
        dtype=np.float64,
    )
    index = {image_id: k for k, image_id in enumerate(data.image_ids)}
    scores: list[list[float]] = [[] for _ in data.image_ids]
    for det in detections:
        scores[index[det.image_id]].append(det.score)
    arrays = [np.asarray(s) for s in scores]
    out = {}
    for t in thresholds:
        counts = np.array([np.count_nonzero(s >= t) for s in arrays], dtype=np.float64)
        out[float(t)] = float(np.abs(counts - truth).mean()) if len(truth) else 0.0
    return out


def validate(
    model: nn.Module,
    data: ValidationSet,
    *,
    device: torch.device | str = "cpu",
    batch_size: int = 8,
    nms_iou: float = 0.45,
    conf: float | None = None,
) -> Validation:
    """Evaluate ``model`` on ``data``; ``conf=None`` picks the count-MAE-minimising threshold
    (ties go to the lower threshold)."""
    detections = predict(model, data, device=device, batch_size=batch_size, nms_iou=nms_iou)
    by_conf = count_mae_by_threshold(data, detections)
    if conf is None:
        conf = min(by_conf, key=lambda t: (by_conf[t], t))
    result = evaluate(data.dataset, detections, conf=conf)
    return Validation(result, float(conf), by_conf, detections)
