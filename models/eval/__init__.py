"""Evaluation: the CEPDOF protocol (COCO AP with exact rotated IoU), precision/recall/F1 at a
confidence threshold, counting errors, and precision-recall plots, and where a detector fails (``breakdown``)."""

from __future__ import annotations

from models.eval.breakdown import Breakdown, RenderMetadata, breakdown, format_breakdown, load_render_metadata
from models.eval.evaluate import DEFAULT_CONF, EvalResult, ImageEval, evaluate
from models.eval.plot import plot_pr
from models.eval.protocol import IOU_THRESHOLDS, MAX_DETS, RECALL_THRESHOLDS
from models.eval.report import format_per_image, format_summary

__all__ = [
    "DEFAULT_CONF",
    "IOU_THRESHOLDS",
    "MAX_DETS",
    "RECALL_THRESHOLDS",
    "Breakdown",
    "EvalResult",
    "ImageEval",
    "RenderMetadata",
    "breakdown",
    "evaluate",
    "format_breakdown",
    "format_per_image",
    "format_summary",
    "load_render_metadata",
    "plot_pr",
]
