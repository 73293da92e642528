"""Accuracy and speed on the labelled real frames: ``python -m models.teacher.measure``.

The frames are read from ``../shared/data/real`` (``--real DIR``); they are never copied into the
project. Labels: ``ytb_000001.json`` there (crowded hall, 89 people) and the hand labels in
``models/teacher/eval/`` (a meeting room, 12 people; three frames of an office, 8, 8 and 7 people).
For each detector (``--detector teacher sarm``) it prints AP50, AP (0.50:0.95), the count error per
frame at the detector's counting threshold and the median seconds per frame (``--repeat`` runs), for
each group of frames: ``sparse`` (the meeting room and office frame 10), ``crowded`` (the hall) and
``office`` (office frames 6, 10 and 14, the camera ``occupancy adapt`` is measured on: its
adaptation runs leave frames 6-14 out). ``--sweep`` also tries the teacher's parameters one at a time.
``--dark`` darkens every frame in a fixed, seeded way first (``darken``), to check low-light
robustness on real frames. ``--config JSON`` sets other ``TeacherConfig`` fields (``'{"window_width":
0.75}'``). ``--phases N`` scores the teacher N times with its sector windows turned by ``k / N`` of
their spacing (and, with ``--dark``, darkened with seed ``k``), ``k = 0 .. N-1``, and prints the
means: with so few labelled people, turning the same windows by a few degrees moves AP50 by 0.02-0.04,
more than most of the differences between settings.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from models.data.formats import Dataset, DetectionRecord, load_dataset
from models.eval import evaluate
from models.teacher.teacher import FisheyeTeacher, TeacherConfig

AP_FLOOR = 0.05
"""Score floor of the boxes that enter AP."""

HERE = Path(__file__).resolve().parent
DEFAULT_REAL = HERE.parents[1].parent / "shared" / "data" / "real"


GROUPS = ("sparse", "crowded", "office")
"""The groups of frames ``measure`` reports, in order."""


@dataclass(frozen=True)
class RealFrame:
    """A labelled real frame: ``image`` path, ``labels`` path and the ``groups`` it is scored in
    (of ``GROUPS``)."""

    image: Path
    labels: Path
    groups: tuple[str, ...]


def real_frames(real: Path = DEFAULT_REAL) -> list[RealFrame]:
    """The labelled real frames present under ``real`` (none when the folder is absent)."""
    office = real / "unlabelled" / "office"
    candidates = [
        RealFrame(real / "Lunch2_000001.jpg", HERE / "eval" / "lunch2-first-frame.json", ("sparse",)),
        RealFrame(office / "frame_10.jpg", HERE / "eval" / "office-frame-10.json", ("sparse", "office")),
        RealFrame(office / "frame_6.jpg", HERE / "eval" / "office-frame-6.json", ("office",)),
        RealFrame(office / "frame_14.jpg", HERE / "eval" / "office-frame-14.json", ("office",)),
        RealFrame(real / "ytb_000001.jpg", real / "ytb_000001.json", ("crowded",)),
    ]
    return [f for f in candidates if f.image.is_file() and f.labels.is_file()]


def darken(image: np.ndarray, seed: int = 0) -> np.ndarray:
    """A dim, noisy version of a BGR frame (fixed by ``seed``): gamma 2.2 dimming to about a fifth
    of the brightness, then sensor noise (sigma 4 grey levels) and 8-bit rounding."""
    rng = np.random.default_rng(seed)
    x = (image.astype(np.float32) / 255.0) ** 2.2 * 0.2
    x = x ** (1 / 2.2) * 255.0 * 0.45 + rng.normal(0.0, 4.0, image.shape)
    return np.clip(np.round(x), 0, 255).astype(np.uint8)


def measure(
    detect: Callable[[np.ndarray], Any],
    frames: list[RealFrame],
    *,
    conf: float,
    repeat: int = 1,
    dark: bool = False,
    dark_seed: int = 0,
) -> dict[str, dict[str, float]]:
    """Per group of ``GROUPS`` with frames: ``ap50``, ``ap``, ``count_mae`` at ``conf``, ``seconds``.

    ``detect`` should return boxes down to a low score floor (``AP_FLOOR``) for AP; counts take
    the boxes at or over ``conf``, the detector's own counting threshold. (ONMS is greedy by score,
    so the boxes over ``conf`` are the same whether or not lower ones were there.)
    """
    out: dict[str, dict[str, float]] = {}
    for kind in GROUPS:
        group = [f for f in frames if kind in f.groups]
        if not group:
            continue
        records: list[DetectionRecord] = []
        seconds: list[float] = []
        datasets = [load_dataset(f.labels) for f in group]
        for frame, gt in zip(group, datasets, strict=True):
            image = cv2.imread(str(frame.image), cv2.IMREAD_COLOR)
            if image is None:
                raise SystemExit(f"{frame.image}: cannot read the image")
            if dark:
                image = darken(image, dark_seed)
            image_id = gt.images[0].id
            for _ in range(repeat):
                start = time.perf_counter()
                found = detect(image)
                seconds.append(time.perf_counter() - start)
            records += [
                DetectionRecord(image_id, b.astype(np.float64), float(s))
                for b, s in zip(found.boxes, found.scores, strict=True)
            ]
        merged = _merge(datasets)
        summary = evaluate(merged, records, conf=conf).summary()
        out[kind] = {
            "ap50": summary["ap50"],
            "ap": summary["ap"],
            "count_mae": summary["count_mae"],
            "count_bias": summary["count_bias"],
            "seconds": statistics.median(seconds),
            "frames": len(group),
        }
    return out


def _merge(datasets: list[Dataset]) -> Dataset:
    return Dataset(
        images=[i for d in datasets for i in d.images],
        annotations_by_image={k: v for d in datasets for k, v in d.annotations_by_image.items()},
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="accuracy and speed on the labelled real frames")
    parser.add_argument("--real", type=Path, default=DEFAULT_REAL, help="the real frames' folder")
    parser.add_argument("--detector", nargs="+", default=["teacher", "sarm"], choices=["teacher", "sarm"])
    parser.add_argument("--weights", help="SARM weights (default: the shipped ones)")
    parser.add_argument("--input-size", type=int, help="SARM input size (default: the weights')")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per frame (median)")
    parser.add_argument("--dark", action="store_true", help="darken the frames first (fixed seed)")
    parser.add_argument("--sweep", action="store_true", help="also vary the teacher's parameters")
    parser.add_argument(
        "--no-low-light", action="store_true", help="the teacher without its dim-frame brightening"
    )
    parser.add_argument(
        "--config", type=json.loads, default={}, metavar="JSON", help="other TeacherConfig fields"
    )
    parser.add_argument(
        "--phases", type=int, default=1, help="mean over N turns of the teacher's windows (and dark seeds)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object per row")
    parser.add_argument(
        "--only", metavar="TEXT", help="only the frames whose path contains TEXT (e.g. office)"
    )
    args = parser.parse_args(argv)
    frames = [f for f in real_frames(args.real) if args.only is None or args.only in str(f.image)]
    if not frames:
        raise SystemExit(f"{args.real}: no labelled real frames there (it needs ../shared/data/real)")
    if args.phases < 1:
        raise SystemExit(f"--phases must be at least 1, got {args.phases}")

    from models.detector import load_detector

    rows: list[tuple[str, Any, float]] = []
    for name in args.detector:
        if name == "teacher":
            config = replace(TeacherConfig(low_light=not args.no_low_light), **args.config)
            label = "teacher" + "".join(f" {k}={v}" for k, v in args.config.items())
            if args.phases > 1:
                result = phase_mean(config, frames, args.phases, dark=args.dark, repeat=args.repeat)
                _print_row(
                    f"{label} (mean of {args.phases} phases)", config.conf_threshold, result, args.json
                )
            else:
                rows.append(_teacher_row(label, config))
            if args.sweep:
                rows += _sweep()
        else:
            sarm = load_detector(args.weights, input_size=args.input_size)
            conf = sarm.conf_threshold
            sarm.conf_threshold = AP_FLOOR
            rows.append((f"sarm {sarm.meta.variant} @{sarm.input_size}", sarm.detect, conf))
    for label, detect, conf in rows:
        result = measure(detect, frames, conf=conf, repeat=args.repeat, dark=args.dark)
        _print_row(label, conf, result, args.json)


def _print_row(label: str, conf: float, result: dict[str, dict[str, float]], as_json: bool) -> None:
    if as_json:
        print(json.dumps({"detector": label, "conf": conf, **result}), flush=True)
        return
    cells = [
        f"{kind} ({r['frames']:.0f}): AP50 {r['ap50']:.3f} AP {r['ap']:.3f} count MAE {r['count_mae']:.2f} "
        f"(bias {r['count_bias']:+.2f}) {r['seconds']:.2f} s"
        for kind, r in result.items()
    ]
    print(f"{label} conf {conf:.2f} | " + " | ".join(cells), flush=True)


def phase_mean(
    config: TeacherConfig, frames: list[RealFrame], phases: int, *, dark: bool = False, repeat: int = 1
) -> dict[str, dict[str, float]]:
    """``measure`` of the teacher with ``config``, averaged over ``phases`` turns of its sector
    windows (``config.phase`` plus ``k / phases`` of their spacing; dark frames darkened with seed
    ``k``): per group the mean of every figure, and ``ap50_by_phase``'s values as ``ap50_k``."""
    runs = []
    for k in range(phases):
        turned = replace(config, phase=config.phase + 360.0 / config.rotations * k / phases)
        _, detect, conf = _teacher_row("teacher", turned)
        runs.append(measure(detect, frames, conf=conf, repeat=repeat, dark=dark, dark_seed=k))
    out: dict[str, dict[str, float]] = {}
    for kind, first in runs[0].items():
        out[kind] = {key: statistics.mean(r[kind][key] for r in runs) for key in first}
        out[kind].update({f"ap50_{k}": r[kind]["ap50"] for k, r in enumerate(runs)})
    return out


def _sweep() -> list[tuple[str, Any, float]]:
    base = TeacherConfig()
    trials: list[dict[str, Any]] = [
        {"rotations": 16},
        {"rotations": 32},
        {"sector_half_angle": 10.0},
        {"sector_half_angle": 20.0},
        {"centre_rotations": 0},
        {"centre_rotations": 4},
        {"window": 0.8},
        {"window": 1.2},
        {"window_width": 0.75},
        {"input_size": 352},
        {"radial_angle": False},
        {"side_margin": 0.0},
        {"side_margin": 8.0},
        {"nms_threshold": 0.3},
        {"nms_threshold": 0.5},
        {"conf_threshold": 0.3},
        {"conf_threshold": 0.4},
    ]
    return [
        _teacher_row("teacher " + " ".join(f"{k}={v}" for k, v in t.items()), replace(base, **t))
        for t in trials
    ]


def _teacher_row(label: str, config: TeacherConfig) -> tuple[str, Any, float]:
    """A teacher that keeps boxes down to ``AP_FLOOR``, counted at ``config.conf_threshold``."""
    floor = replace(config, conf_threshold=AP_FLOOR, min_score=min(config.min_score, AP_FLOOR))
    return (label, FisheyeTeacher(floor).detect, config.conf_threshold)


if __name__ == "__main__":
    main()
