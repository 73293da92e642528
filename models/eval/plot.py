"""Precision-recall curves of an ``EvalResult`` as a PNG (matplotlib, Agg backend)."""

from __future__ import annotations

import os
from pathlib import Path

from models.eval.evaluate import EvalResult


def plot_pr(result: EvalResult, path: str | os.PathLike[str], *, title: str | None = None) -> Path:
    """Draw COCO's interpolated precision against recall at IoU 0.5 and 0.75, with the operating
    point at ``result.conf`` (IoU 0.5), and write it to ``path`` (PNG, atomically). Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(path)
    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    try:
        recall = result.recall_thresholds
        for t_index, style in ((0, "-"), (5, "--")):
            curve = result.precision_curve[t_index]
            if (curve < 0).all():
                continue
            iou = result.iou_thresholds[t_index]
            ap = result.ap50 if t_index == 0 else result.ap75
            label = f"IoU {iou:.2f}  AP {ap:.3f}" if ap is not None else f"IoU {iou:.2f}"
            ax.plot(recall, curve, style, label=label)
        if result.precision is not None and result.recall is not None:
            ax.plot(
                [result.recall],
                [result.precision],
                "o",
                color="black",
                label=f"conf {result.conf:g}: P {result.precision:.3f} R {result.recall:.3f}",
            )
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("recall")
        ax.set_ylabel("precision")
        ax.grid(True, alpha=0.3)
        ap_all = f"AP {result.ap:.3f}" if result.ap is not None else "AP n/a"
        ax.set_title(title or f"{ap_all} (IoU 0.50:0.95), {result.images} images, {result.gt} gt")
        ax.legend(loc="lower left")
        tmp = out.with_name(f".{out.name}.tmp.png")
        try:
            fig.savefig(tmp, format="png")
            os.replace(tmp, out)
        finally:
            tmp.unlink(missing_ok=True)
    finally:
        plt.close(fig)
    return out
