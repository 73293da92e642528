"""fisheye occupancy's detector library: rotated boxes, ONMS, the SARM rotated-YOLO, evaluation.

Boxes are ``[cx, cy, w, h, degrees clockwise]`` in image pixels everywhere (see ``models.boxes``).
This package never imports ``service`` or ``clients``.

The public names below are loaded on first use, so ``import models`` stays cheap for tools that need
only part of the library.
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
    "rotated_iou": "models.rotated_iou",
    "onms": "models.onms",
    "DataError": "models.errors",
    "WeightsError": "models.errors",
    "load_detector": "models.detector",
    "Detector": "models.detector",
    "Detections": "models.detector",
    "build_model": "models.net",
}

__all__ = [  # noqa: RUF022 - grouped like _EXPORTS
    "BOX_DIM",
    "box_corners",
    "box_area",
    "normalize_angle",
    "rotated_iou",
    "onms",
    "DataError",
    "WeightsError",
    "load_detector",
    "Detector",
    "Detections",
    "build_model",
]

if TYPE_CHECKING:
    from models.boxes import BOX_DIM, box_area, box_corners, normalize_angle
    from models.detector import Detections, Detector, load_detector
    from models.errors import DataError, WeightsError
    from models.net import build_model
    from models.onms import onms
    from models.rotated_iou import rotated_iou


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'models' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
