"""fisheye occupancy's detector library: rotated boxes, ONMS, the SARM rotated-YOLO, evaluation.

Boxes are ``[cx, cy, w, h, degrees clockwise]`` in image pixels everywhere (see ``models.boxes``).
This package never imports ``service`` or ``clients``.

The public names below are loaded on first use, so ``import models`` stays cheap for tools that need
only part of the library. No submodule is named like a public name: importing ``models.X`` sets the
package attribute ``X`` to that module, which would hide a function ``X`` exported here (hence
``models.iou`` for ``rotated_iou`` and ``models.nms`` for ``onms``).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# public name -> module that defines it (an explicit, ordered list; no discovery by import magic)
_EXPORTS: dict[str, str] = {
    "BOX_DIM": "models.boxes",
    "box_corners": "models.boxes",
    "box_area": "models.boxes",
    "normalize_angle": "models.boxes",
    "rotated_iou": "models.iou",
    "rotated_iou_pairs": "models.iou",
    "onms": "models.nms",
    "DataError": "models.errors",
    "WeightsError": "models.errors",
    "load_detector": "models.detector",
    "Detector": "models.detector",
    "Detections": "models.detector",
    "load_teacher": "models.teacher",
    "FisheyeTeacher": "models.teacher",
    "build_model": "models.net",
    "RotatedYolo": "models.net",
    "decode_outputs": "models.decode",
    "RotatedYoloLoss": "models.loss",
    "letterbox": "models.preprocess",
    "Letterbox": "models.preprocess",
    "WeightsMeta": "models.weights",
    "save_weights": "models.weights",
    "load_weights": "models.weights",
    "export_model": "models.export",
    "SceneRenderer": "models.synth",
    "render_dataset": "models.synth",
    "evaluate": "models.eval",
    "plot_pr": "models.eval",
    "load_dataset": "models.data.formats",
    "load_detections": "models.data.formats",
    "write_detections": "models.data.formats",
    "write_dataset": "models.data.formats",
    "TrainConfig": "models.train",
    "TrainingSet": "models.data.dataset",
}

__all__ = [  # noqa: RUF022 - grouped like _EXPORTS
    "BOX_DIM",
    "box_corners",
    "box_area",
    "normalize_angle",
    "rotated_iou",
    "rotated_iou_pairs",
    "onms",
    "DataError",
    "WeightsError",
    "load_detector",
    "Detector",
    "Detections",
    "load_teacher",
    "FisheyeTeacher",
    "build_model",
    "RotatedYolo",
    "decode_outputs",
    "RotatedYoloLoss",
    "letterbox",
    "Letterbox",
    "WeightsMeta",
    "save_weights",
    "load_weights",
    "export_model",
    "SceneRenderer",
    "render_dataset",
    "evaluate",
    "plot_pr",
    "load_dataset",
    "load_detections",
    "write_detections",
    "write_dataset",
    "TrainConfig",
    "TrainingSet",
]

if TYPE_CHECKING:
    from models.boxes import BOX_DIM, box_area, box_corners, normalize_angle
    from models.data.dataset import TrainingSet
    from models.data.formats import load_dataset, load_detections, write_dataset, write_detections
    from models.decode import decode_outputs
    from models.detector import Detections, Detector, load_detector
    from models.errors import DataError, WeightsError
    from models.eval import evaluate, plot_pr
    from models.export import export_model
    from models.iou import rotated_iou, rotated_iou_pairs
    from models.loss import RotatedYoloLoss
    from models.net import RotatedYolo, build_model
    from models.nms import onms
    from models.preprocess import Letterbox, letterbox
    from models.synth import SceneRenderer, render_dataset
    from models.teacher import FisheyeTeacher, load_teacher
    from models.train import TrainConfig
    from models.weights import WeightsMeta, load_weights, save_weights


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'models' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
