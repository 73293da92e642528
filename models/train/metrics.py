"""Training metrics: CSV logs (one row per epoch, one per logging interval of steps) and the
training-curve PNG (loss parts against steps; validation AP50 and count MAE against epochs)."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

LOSS_PARTS: tuple[str, ...] = ("xy", "wh", "angle", "conf_pos", "conf_neg")

EPOCH_COLUMNS: tuple[str, ...] = (
    "epoch",
    "step",
    "lr",
    "loss",
    *LOSS_PARTS,
    "images_per_s",
    "elapsed_s",
    "val_ap",
    "val_ap50",
    "val_count_mae",
    "val_conf",
    "truncated",
)
STEP_COLUMNS: tuple[str, ...] = ("epoch", "step", "lr", "loss", *LOSS_PARTS)


class CsvLog:
    """Appends rows with fixed ``columns`` to a CSV file (the header is written once)."""

    def __init__(self, path: str | os.PathLike[str], columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)

    def reset(self, rows: Sequence[Mapping[str, Any]] = ()) -> None:
        """Rewrite the file with a header and ``rows`` (used when a run starts or resumes)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, self.columns, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)

    def append(self, row: Mapping[str, Any]) -> None:
        with self.path.open("a", newline="") as fh:
            csv.DictWriter(fh, self.columns, extrasaction="ignore").writerow(row)


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, float]]:
    """Rows of a metrics CSV as floats (empty cells become NaN)."""
    with Path(path).open(newline="") as fh:
        return [
            {k: float(v) if v not in ("", None) else math.nan for k, v in row.items()}
            for row in csv.DictReader(fh)
        ]


def plot_curves(
    steps: Sequence[Mapping[str, float]], epochs: Sequence[Mapping[str, float]], path: str | os.PathLike[str]
) -> Path:
    """Write the training-curve PNG: loss parts per step (log scale) and validation per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_loss, ax_val) = plt.subplots(1, 2, figsize=(12, 4.5))
    if steps:
        x = [r["step"] for r in steps]
        for name in ("loss", *LOSS_PARTS):
            ys = [max(r.get(name, math.nan), 1e-6) for r in steps]
            ax_loss.plot(x, ys, label=name, linewidth=2.0 if name == "loss" else 1.0)
        ax_loss.set_yscale("log")
        ax_loss.legend(fontsize=8)
    ax_loss.set_xlabel("optimiser step")
    ax_loss.set_title("training loss (per image)")
    ax_loss.grid(True, alpha=0.3)
    if epochs:
        x = [r["epoch"] for r in epochs]
        ax_val.plot(x, [r.get("val_ap50", math.nan) for r in epochs], "o-", label="val AP50")
        ax_val.plot(x, [r.get("val_ap", math.nan) for r in epochs], "s-", label="val AP")
        ax_val.set_ylim(0, 1)
        ax_mae = ax_val.twinx()
        ax_mae.plot(
            x, [r.get("val_count_mae", math.nan) for r in epochs], "^--", color="tab:red", label="count MAE"
        )
        ax_mae.set_ylabel("count MAE (people)", color="tab:red")
        ax_val.legend(loc="lower left", fontsize=8)
    ax_val.set_xlabel("epoch")
    ax_val.set_title("validation")
    ax_val.grid(True, alpha=0.3)
    fig.tight_layout()
    target = Path(path)
    fig.savefig(target, dpi=100)
    plt.close(fig)
    return target
