"""fisheye occupancy's detector library: rotated boxes, ONMS, the SARM rotated-YOLO, evaluation.

Boxes are ``[cx, cy, w, h, degrees clockwise]`` in image pixels everywhere (see ``models.boxes``).
This package never imports ``service`` or ``clients``.

The public names are the ``TYPE_CHECKING`` imports below, written once: mypy reads them there, and
``__getattr__`` reads the same lines from this file's source (``ast``, on first use) and imports a
name's module only when the name is used, so ``import models`` stays cheap for tools that need only
part of the library. A name table beside the imports, or a stub ``__init__.pyi``, would be a second
copy to keep in step, and mypy cannot see imports made at run time.

No submodule is named like a public name: importing ``models.X`` sets the package attribute ``X`` to
that module, which would hide a function ``X`` exported here (hence ``models.iou`` for
``rotated_iou`` and ``models.nms`` for ``onms``).
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the public names; ``name as name``: re-exported (PEP 484)
    from models.boxes import BOX_DIM as BOX_DIM
    from models.boxes import box_area as box_area
    from models.boxes import box_corners as box_corners
    from models.boxes import normalize_angle as normalize_angle
    from models.data.dataset import TrainingSet as TrainingSet
    from models.data.formats import load_dataset as load_dataset
    from models.data.formats import load_detections as load_detections
    from models.data.formats import write_dataset as write_dataset
    from models.data.formats import write_detections as write_detections
    from models.decode import decode_outputs as decode_outputs
    from models.detector import Detections as Detections
    from models.detector import Detector as Detector
    from models.detector import load_detector as load_detector
    from models.errors import DataError as DataError
    from models.errors import WeightsError as WeightsError
    from models.eval import evaluate as evaluate
    from models.eval import plot_pr as plot_pr
    from models.export import export_model as export_model
    from models.fusion import fuse_boxes as fuse_boxes
    from models.iou import rotated_iou as rotated_iou
    from models.iou import rotated_iou_pairs as rotated_iou_pairs
    from models.loss import RotatedYoloLoss as RotatedYoloLoss
    from models.net import RotatedYolo as RotatedYolo
    from models.net import build_model as build_model
    from models.nms import onms as onms
    from models.preprocess import Letterbox as Letterbox
    from models.preprocess import letterbox as letterbox
    from models.synth import SceneRenderer as SceneRenderer
    from models.synth import render_dataset as render_dataset
    from models.teacher import FisheyeTeacher as FisheyeTeacher
    from models.teacher import load_teacher as load_teacher
    from models.train import TrainConfig as TrainConfig
    from models.weights import WeightsMeta as WeightsMeta
    from models.weights import load_weights as load_weights
    from models.weights import save_weights as save_weights


@functools.cache
def _exports() -> dict[str, str]:
    """Public name -> the module that defines it, from the ``TYPE_CHECKING`` block above."""
    import ast

    with open(__file__, encoding="utf-8") as source:
        tree = ast.parse(source.read(), filename=__file__)
    block = next(n for n in tree.body if isinstance(n, ast.If) and ast.unparse(n.test) == "TYPE_CHECKING")
    return {
        alias.asname or alias.name: node.module
        for node in block.body
        if isinstance(node, ast.ImportFrom) and node.module
        for alias in node.names
    }


def __getattr__(name: str) -> Any:
    """A public name (imported on first use and then kept), or ``__all__`` (every public name)."""
    import importlib

    exports = _exports()
    if name == "__all__":
        value: Any = list(exports)
    elif name in exports:
        value = getattr(importlib.import_module(exports[name]), name)
    else:
        raise AttributeError(f"module 'models' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_exports()})
