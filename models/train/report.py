"""Evaluate a weights file on a dataset: ``python -m models.train.report WEIGHTS DATA [...]``.

Prints one JSON object per dataset with AP, AP50, count MAE (at the weights' counting threshold,
or ``--conf``) and the count-MAE-minimising threshold on that dataset. With ``--write-metrics
PREFIX`` the figures are stored in the weights' metadata as ``PREFIX_ap50``, ``PREFIX_count_mae``,
... (the file is rewritten with the same weights). ``--breakdown`` adds recall by person size, radius
and lighting (``models.eval.breakdown``) under ``"breakdown"``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from models.eval import breakdown, load_render_metadata
from models.net import build_model
from models.train.validate import ValidationSet, validate
from models.weights import load_weights, save_weights


def evaluate_weights(
    weights: str | Path,
    source: str | Path,
    *,
    input_size: int | None = None,
    conf: float | None = None,
    with_breakdown: bool = False,
) -> dict[str, Any]:
    """Figures of ``weights`` on the dataset ``source`` at ``input_size`` (default: the weights')."""
    state, meta = load_weights(weights)
    size = input_size or meta.input_size
    model = build_model(meta.variant, attention=meta.attention, input_size=meta.input_size)
    model.load_state_dict(state)
    data = ValidationSet.load(source, size)
    threshold = meta.conf_threshold if conf is None else conf
    v = validate(model, data, nms_iou=meta.nms_threshold, conf=threshold)
    best_conf = min(v.count_mae_by_conf, key=lambda t: (v.count_mae_by_conf[t], t))
    s = v.result.summary()
    counts = [(e.gt_count, e.dt_count) for e in v.result.per_image]
    figures = {
        "data": str(source),
        "input_size": size,
        "images": s["images"],
        "gt": s["gt"],
        "conf": threshold,
        "ap": s["ap"],
        "ap50": s["ap50"],
        "ap75": s["ap75"],
        "precision": s["precision"],
        "recall": s["recall"],
        "count_mae": s["count_mae"],
        "count_bias": s["count_bias"],
        "best_conf_on_this_data": best_conf,
        "count_mae_at_best_conf": v.count_mae_by_conf[best_conf],
        "counts_gt_dt": counts if len(counts) <= 5 else None,
    }
    if with_breakdown:
        found = load_render_metadata(source)
        where = breakdown(
            data.dataset,
            v.detections,
            conf=threshold,
            conditions=found.conditions,
            discs=found.discs,
            visibility=found.visibility,
        )
        figures["breakdown"] = where.summary()
    return figures


def write_metrics(weights: str | Path, prefix: str, figures: dict[str, Any]) -> None:
    """Store ``figures`` (numbers only) as ``prefix_name`` in the weights' metadata."""
    state, meta = load_weights(weights)
    model = build_model(meta.variant, attention=meta.attention, input_size=meta.input_size)
    model.load_state_dict(state)
    metrics = dict(meta.metrics)
    for key, value in figures.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            metrics[f"{prefix}_{key}"] = float(value)
    save_weights(weights, model, replace(meta, metrics=metrics, created="", sha256=""))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m models.train.report", description=__doc__)
    parser.add_argument("weights")
    parser.add_argument("data", nargs="+")
    parser.add_argument("--input-size", type=int, default=None)
    parser.add_argument("--conf", type=float, default=None)
    parser.add_argument("--write-metrics", default=None, metavar="PREFIX")
    parser.add_argument("--breakdown", action="store_true", help="add recall by size, radius, lighting")
    args = parser.parse_args(argv)
    for source in args.data:
        figures = evaluate_weights(
            args.weights, source, input_size=args.input_size, conf=args.conf, with_breakdown=args.breakdown
        )
        print(json.dumps(figures))
        if args.write_metrics:
            write_metrics(args.weights, args.write_metrics, figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
