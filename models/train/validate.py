"""Validation during and after training: detections on a held-out set, evaluated with the project's
CEPDOF-protocol evaluator, and the counting threshold that minimises the count error.

Detections are produced the way ``models.detector`` does it: letterbox, forward, decode, a low score
floor, ONMS, boxes mapped back to original pixels. AP is computed on all of them; the count at a
threshold ``t`` is the number of ONMS survivors with ``score >= t`` (thresholding after ONMS gives
the same boxes as before it: a suppressed box is always outscored by its suppressor).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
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


def count_mae_by_threshold(result: EvalResult, thresholds: Sequence[float] = CONF_GRID) -> dict[float, float]:
    """Mean absolute count error over the frames of an evaluation for each counting threshold
    (``EvalResult.count_errors_at``: a detection on an ignored box counts on neither side)."""
    return {
        float(t): float(np.abs(result.count_errors_at(t)).mean()) if result.per_image else 0.0
        for t in thresholds
    }


def cross_fitted_count_errors(
    result: EvalResult,
    thresholds: Sequence[float] = CONF_GRID,
    group: Callable[[ImageId], object] | None = None,
) -> np.ndarray:
    """``[images]`` count errors (predicted minus true), each at a threshold chosen without its frame.

    The frames are split in two halves, alternately (spread over time); each half is counted at the
    threshold that minimises the count MAE on the other half. A threshold chosen on the very frames
    it is checked on would fit their counts whatever the detector, and one chosen on the frames a
    model trained on is too high for frames it did not see (its scores are higher on those: on the
    office camera it made SARM count 1.3 people a frame too few on the held-back frames). With
    ``group`` (an image id -> its group, say its burst), the halves alternate whole groups in the
    order they first appear, so that frames alike are never on both sides.
    """
    n = len(result.per_image)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    errors = {float(t): result.count_errors_at(t) for t in thresholds}
    keys = [group(e.image_id) if group is not None else i for i, e in enumerate(result.per_image)]
    order = {k: i for i, k in enumerate(dict.fromkeys(keys))}
    first = np.array([order[k] % 2 == 0 for k in keys], dtype=bool)
    out = np.zeros(n, dtype=np.int64)
    for test in (first, ~first):
        fit = ~test if (~test).any() else test
        best = min(errors, key=lambda t: (float(np.abs(errors[t][fit]).mean()), t))
        out[test] = errors[best][test]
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
    result = evaluate(data.dataset, detections, conf=CONF_GRID[0] if conf is None else conf)
    by_conf = count_mae_by_threshold(result)
    if conf is None:
        conf = min(by_conf, key=lambda t: (by_conf[t], t))
        result = evaluate(data.dataset, detections, conf=conf)
    return Validation(result, float(conf), by_conf, detections)
