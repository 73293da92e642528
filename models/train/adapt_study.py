"""Fine-tuning settings of site adaptation compared on a real camera: ``python -m models.train.adapt_study``.

The office camera's frames (``../shared/data/real/unlabelled/office``; never copied into the project)
are labelled once by the teacher, as ``occupancy adapt`` labels them (frames 6-14 left out, every
fifth of the rest held back, their counts checked against labels refined across bursts as the
daemon's are; cached in ``--work``: ``label_once``), then each ``--run NAME:key=value,...`` fine-tunes
the shipped SARM weights on them for ``--epochs`` epochs with those ``TrainConfig`` fields changed
from ``occupancy adapt``'s settings. For each run it prints one JSON line: the agreement with the
teacher on the held-back frames (AP50, AP, cross-fitted count error and bias, as ``adapt``
measures them) and the figures against the hand labels of frames 6, 10 and 14,
lit and darkened (``models.teacher.measure``). Epochs, not minutes, make runs comparable on a busy
machine.
"""

from __future__ import annotations

import argparse
import ast
import json
import re
import time
from collections.abc import Iterator
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from models.teacher.measure import AP_FLOOR, DEFAULT_REAL, measure, real_frames

LEFT_OUT = range(6, 15)
"""Office frames never trained on: the hand-labelled 6, 10 and 14 and their neighbours."""


def parse_run(text: str) -> tuple[str, dict[str, Any]]:
    """``"lr1e-2:lr=0.01,freeze_blocks=0"`` -> ``("lr1e-2", {"lr": 0.01, "freeze_blocks": 0})``."""
    name, _, fields = text.partition(":")
    if not name:
        raise ValueError(f"{text!r}: a run needs a name before ':'")
    out: dict[str, Any] = {}
    for item in filter(None, fields.split(",")):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"{text!r}: {item!r} is not key=value")
        try:
            out[key.strip()] = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            out[key.strip()] = value.strip()
    return name, out


def label_once(real: Path, work: Path) -> Path:
    """The teacher's labels of the office frames in ``work/labels``, made once: ``train`` and
    ``holdout`` (each frame's own, as ``occupancy adapt`` labels frames without bursts),
    ``holdout-counts`` (the held-back frames refined across a burst of the frames two before to two
    after each, as the daemon's bursts give them: the count check's reference; not the bursts'
    other frames, which here are training frames) and ``train-refined``
    (every training frame's, refined the same way: ``--run NAME:labels=refined``). The hand-labelled
    frames and their neighbours are in no burst."""
    import cv2

    from models.teacher import TeacherConfig, load_teacher
    from models.teacher.labels import LabelOutput, label_bursts
    from models.train.adapt import BURST_REFINE, HOLDOUT_COUNTS, AdaptConfig, split_holdout

    labels = work / "labels"
    if (labels / "train-refined" / "annotations.json").is_file():
        return labels
    office = real / "unlabelled" / "office"
    number = {int(re.findall(r"\d+", p.stem)[0]): p for p in office.glob("frame_*.jpg")}
    kept = sorted(n for n in number if n not in LEFT_OUT)
    if len(kept) < 10:
        raise SystemExit(f"{office}: too few frames ({len(kept)}); it needs ../shared/data/real")
    train, held = split_holdout(kept, AdaptConfig().holdout)
    teacher = _Memo(load_teacher(conf_threshold=AdaptConfig().floor))

    def image(n: int) -> np.ndarray:
        found = cv2.imread(str(number[n]), cv2.IMREAD_COLOR)
        if found is None:
            raise SystemExit(f"{number[n]}: cannot read the image")
        return found

    def bursts(items: list[int], reach: int) -> Iterator[list[tuple[str, np.ndarray, float]]]:
        for n in items:
            span = [m for m in range(n - reach, n + reach + 1) if m in number and m not in LEFT_OUT]
            yield [(number[m].stem, image(m), float(m - n)) for m in span]

    conf, floor = TeacherConfig().conf_threshold, AdaptConfig().floor
    own = LabelOutput(labels / "train", refined=False, only_at=0.0)
    label_bursts(teacher, bursts(train, 2), labels / "train-refined", conf=conf, floor=floor,
                 refine=BURST_REFINE, only_at=0.0, also=[own])  # fmt: skip
    own = LabelOutput(labels / "holdout", refined=False, only_at=0.0)
    label_bursts(teacher, bursts(held, 2), labels / HOLDOUT_COUNTS, conf=conf, floor=floor,
                 refine=BURST_REFINE, only_at=0.0, also=[own])  # fmt: skip
    return labels


class _Memo:
    """A detector whose answers are kept per image (a burst's frames are labelled in several bursts)."""

    def __init__(self, detector: Any) -> None:
        self.detector = detector
        self.seen: dict[int, Any] = {}

    def detect(self, frame_bgr: np.ndarray) -> Any:
        key = hash(frame_bgr.tobytes())
        if key not in self.seen:
            self.seen[key] = self.detector.detect(frame_bgr)
        return self.seen[key]


def run_one(
    name: str, fields: dict[str, Any], labels: Path, work: Path, epochs: int, real: Path
) -> dict[str, Any]:
    """Fine-tune with ``fields`` changed and measure (see the module docstring)."""
    from models.detector import DEFAULT_WEIGHTS, load_detector
    from models.train.adapt import HOLDOUT_COUNTS, AdaptConfig, agreement, fine_tuning_config
    from models.train.loop import train

    init = Path(fields.pop("init", DEFAULT_WEIGHTS))
    train_labels = {"raw": "train", "refined": "train-refined"}[fields.pop("labels", "raw")]
    cfg = fine_tuning_config(
        init, labels / train_labels, labels / "holdout", work / "runs" / name, AdaptConfig(), 43
    )
    cfg = replace(cfg, epochs=epochs, max_minutes=None, val_every=1, until_ap50=None,
                  command="python -m models.train.adapt_study")  # fmt: skip
    cfg = replace(cfg, **fields)
    started = time.monotonic()
    result = train(cfg, progress=False)
    held = agreement(result.weights, labels / "holdout", counts_dir=labels / HOLDOUT_COUNTS)
    conf = held["conf"]
    sarm = load_detector(result.weights)
    sarm.conf_threshold = AP_FLOOR
    office = [f for f in real_frames(real) if "office" in f.groups]
    lit = measure(sarm.detect, office, conf=conf)["office"]
    dark = measure(sarm.detect, office, conf=conf, dark=True)["office"]
    keys = ("ap50", "ap", "count_mae", "count_bias")
    return {
        "run": name,
        "changed": fields,
        "labels": train_labels,
        "epochs": result.epochs_done,
        "best_epoch": result.best_epoch,
        "seconds": round(time.monotonic() - started),
        "teacher_held_back": {k: round(held[k], 3) for k in (*keys, "conf")},
        "hand_labels": {k: round(lit[k], 3) for k in keys},
        "hand_labels_dark": {k: round(dark[k], 3) for k in keys},
        "settings": {k: v for k, v in asdict(cfg).items() if k in ("lr", "freeze_blocks", "batch", "epochs")},
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="site adaptation's fine-tuning settings on a real camera")
    parser.add_argument("--real", type=Path, default=DEFAULT_REAL, help="the real frames' folder")
    parser.add_argument("--work", type=Path, required=True, help="labels and runs are kept here")
    parser.add_argument("--epochs", type=int, default=40, help="epochs of each run (40)")
    parser.add_argument(
        "--run", action="append", required=True, metavar="NAME:key=value,...", help="one run (repeatable)"
    )
    args = parser.parse_args(argv)
    try:
        runs = [parse_run(text) for text in args.run]
    except ValueError as err:
        parser.error(str(err))
    labels = label_once(args.real, args.work)
    for name, fields in runs:
        print(json.dumps(run_one(name, fields, labels, args.work, args.epochs, args.real)), flush=True)


if __name__ == "__main__":
    main()
