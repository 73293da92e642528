"""Teacher labels raw and refined across bursts, on the labelled office frames:
``python -m models.teacher.refine_measure``.

The office camera's 63 consecutive frames (``../shared/data/real/unlabelled/office/frame_N.jpg``,
never copied into the project) have hand labels for frames 6, 10 and 14 (``models/teacher/eval/``).
The teacher labels the frames the bursts need as ``occupancy label`` does (boxes down to
``--floor``); for each labelled frame, the raw labels are its own boxes and the refined ones come
from a burst of ``--bursts`` frames centred on it (``models.teacher.refine.refine_burst``; 5 frames:
4-8, 8-12, 12-16). Labels are scored as detections with their scores, as ``models.teacher.measure``
scores a detector: AP50, AP (0.50:0.95) and the count error at the teacher's counting threshold,
per frame and over the three. The dark rows darken every frame first (``measure.darken``; the
labelled frames with seed 0 as ``measure --dark`` does, the others with their frame number as the
seed, so the noise changes from frame to frame as a sensor's does). ``--cache FILE`` keeps the
teacher's boxes between runs (the teacher is most of the cost). Figures: docs/LABELS.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from models.data.formats import DetectionRecord, load_dataset
from models.eval import evaluate
from models.teacher import TeacherConfig, load_teacher
from models.teacher.measure import DEFAULT_REAL, HERE, _merge, darken
from models.teacher.refine import BurstFrame, RefineConfig, refine_burst

LABELLED = (6, 10, 14)
"""The office frames with hand labels."""

Boxes = dict[str, tuple[np.ndarray, np.ndarray]]
"""``"<dark>/<frame>"`` -> the teacher's ``([N, 5] boxes, [N] scores)``."""


def teacher_boxes(real: Path, frames: list[int], floor: float, dark: bool) -> Boxes:
    """The teacher's boxes (down to ``floor``, as ``occupancy label`` keeps them) of office frames."""
    teacher = load_teacher(conf_threshold=floor)
    out: Boxes = {}
    for n in frames:
        path = real / "unlabelled" / "office" / f"frame_{n}.jpg"
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise SystemExit(f"{path}: cannot read the image (it needs ../shared/data/real)")
        if dark:
            image = darken(image, seed=0 if n in LABELLED else n)
        found = teacher.detect(image)
        out[f"{int(dark)}/{n}"] = (found.boxes.astype(np.float64), found.scores.astype(np.float64))
    return out


def labels_of(
    boxes: Boxes, frame: int, dark: bool, burst: int, config: RefineConfig, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Frame ``frame``'s labels: the teacher's (``burst`` 1) or refined over the burst centred on it."""
    if burst <= 1:
        return boxes[f"{int(dark)}/{frame}"]
    span = range(frame - burst // 2, frame - burst // 2 + burst)
    burst_frames = [BurstFrame(*boxes[f"{int(dark)}/{n}"], float(n)) for n in span]
    refined = refine_burst(burst_frames, *size, config)[list(span).index(frame)]
    return refined.boxes, refined.scores


def score(labels: dict[int, tuple[np.ndarray, np.ndarray]], conf: float) -> dict[str, dict[str, float]]:
    """AP50, AP, count error (and its sign) per labelled frame and over all of them."""
    datasets = {n: load_dataset(HERE / "eval" / f"office-frame-{n}.json") for n in labels}
    records = {
        n: [DetectionRecord(datasets[n].images[0].id, b, float(s)) for b, s in zip(*labels[n], strict=True)]
        for n in labels
    }
    out: dict[str, dict[str, float]] = {}
    for n, gt in datasets.items():
        s = evaluate(gt, records[n], conf=conf).summary()
        out[f"frame {n}"] = {"ap50": s["ap50"], "ap": s["ap"], "count_error": s["count_bias"]}
    merged = _merge(list(datasets.values()))
    s = evaluate(merged, [r for rs in records.values() for r in rs], conf=conf).summary()
    out["office"] = {"ap50": s["ap50"], "ap": s["ap"], "count_error": s["count_mae"]}
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="teacher labels raw and refined over bursts, office frames")
    parser.add_argument("--real", type=Path, default=DEFAULT_REAL, help="the real frames' folder")
    parser.add_argument("--floor", type=float, default=0.2, help="the teacher's floor (occupancy label's)")
    parser.add_argument("--bursts", type=int, nargs="+", default=[5], help="burst lengths (odd), 1: raw")
    parser.add_argument("--cache", type=Path, help="JSON file keeping the teacher's boxes between runs")
    parser.add_argument("--json", action="store_true", help="print one JSON object per row")
    args = parser.parse_args(argv)
    if any(b < 1 or b % 2 == 0 for b in args.bursts):
        raise SystemExit(f"--bursts must be odd and at least 1, got {args.bursts}")
    reach = max(args.bursts) // 2
    frames = list(range(min(LABELLED) - reach, max(LABELLED) + reach + 1))
    boxes = _cached(args, frames)
    conf = TeacherConfig().conf_threshold
    image = load_dataset(HERE / "eval" / f"office-frame-{LABELLED[0]}.json").images[0]
    size = (image.width, image.height)
    variants: list[tuple[str, int, RefineConfig]] = [("raw", 1, RefineConfig())]
    for b in sorted(set(args.bursts) - {1}):
        variants += [
            (f"refined, burst {b}", b, RefineConfig()),
            (f"refined, burst {b}, no drop", b, RefineConfig(min_burst_to_drop=b + 1)),
            (f"refined, burst {b}, own scores", b, RefineConfig(rescore=False)),
        ]
    if not args.json:
        frames_head = " | ".join(f"frame {n}: AP50 / AP / count err" for n in LABELLED)
        print(f"| labels | light | {frames_head} | office (3): AP50 / AP / count MAE |")
        print("|---|---|" + "---|" * (len(LABELLED) + 1))
    for dark in (False, True):
        for name, burst, config in variants:
            labels = {n: labels_of(boxes, n, dark, burst, config, size) for n in LABELLED}
            result = score(labels, conf)
            if args.json:
                print(json.dumps({"labels": name, "dark": dark, "floor": args.floor, **result}))
                continue
            cells = " | ".join(
                f"{r['ap50']:.3f} / {r['ap']:.3f} / {r['count_error']:+.0f}"
                if key != "office"
                else f"{r['ap50']:.3f} / {r['ap']:.3f} / {r['count_error']:.2f}"
                for key, r in result.items()
            )
            print(f"| {name} | {'dark' if dark else 'normal'} | {cells} |", flush=True)


def _cached(args: argparse.Namespace, frames: list[int]) -> Boxes:
    """The teacher's boxes of ``frames``, normal and dark, from ``--cache`` where it has them."""
    doc: dict[str, Any] = {}
    if args.cache is not None and args.cache.is_file():
        doc = json.loads(args.cache.read_text())
    if doc.get("floor") != args.floor:
        doc = {"floor": args.floor, "boxes": {}}
    have = doc["boxes"]
    for dark in (False, True):
        missing = [n for n in frames if f"{int(dark)}/{n}" not in have]
        if missing:
            for key, (b, s) in teacher_boxes(args.real, missing, args.floor, dark).items():
                have[key] = {"boxes": b.tolist(), "scores": s.tolist()}
            if args.cache is not None:
                args.cache.write_text(json.dumps(doc))
    return {
        k: (np.array(v["boxes"], np.float64).reshape(-1, 5), np.array(v["scores"], np.float64))
        for k, v in have.items()
    }


if __name__ == "__main__":
    main()
