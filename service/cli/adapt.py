"""``occupancy adapt --source URL_OR_PATH... --out WEIGHTS.pt``: label-free site adaptation.

Takes frames from a camera URL (``--frames`` frames, ``--interval`` seconds apart), video files
(every ``--every``-th frame), image folders or globs; skips near-duplicates; labels them with the
fisheye teacher; fine-tunes the SARM weights (``--weights``; by default the shipped
``models/weights/default.pt``, the COCO-pretrained ``sarm-nanodet``: README, "Accuracy on real frames") within
``--minutes``; reports the agreement with the teacher on held-back frames before and after; and
writes a weights file, with the calibrated counting threshold and all of this in its metadata, that
``--weights`` and ``model.weights`` accept (``models.train.adapt``). Bad input exits 2 before any
labelling starts.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--source", nargs="+", required=True, metavar="URL_OR_PATH", help="camera URL, video, folder or glob"
    )
    parser.add_argument("--out", required=True, metavar="WEIGHTS.pt", help="weights file to write")
    parser.add_argument(
        "--weights",
        metavar="INIT",
        help="weights to start from (default: the bundled models/weights/default.pt)",
    )
    parser.add_argument("--minutes", type=float, default=30.0, help="fine-tuning budget in minutes (30)")
    parser.add_argument("--max-frames", type=int, default=200, help="distinct frames kept at most (200)")
    parser.add_argument("--every", type=int, default=1, help="videos: consider every N-th frame (1)")
    parser.add_argument("--frames", type=int, default=200, help="camera URLs: frames to take (200)")
    parser.add_argument("--interval", type=float, default=3.0, help="camera URLs: seconds between frames (3)")
    parser.add_argument(
        "--holdout", type=float, default=0.2, help="share of frames held back for checking (0.2)"
    )
    parser.add_argument(
        "--min-change",
        type=float,
        default=2.0,
        help="near-duplicate threshold, grey levels at a lit room's contrast (2)",
    )
    parser.add_argument("--threads", type=int, help="torch / ONNX Runtime threads (default: all cores)")
    parser.add_argument(
        "--work",
        metavar="DIR",
        help="keep the labelled frames and the run here (default: a temporary folder)",
    )
    parser.add_argument(
        "--until-ap50",
        type=float,
        metavar="A",
        help="stop fine-tuning once two checks in a row reach this held-back AP50",
    )
    parser.add_argument(
        "--bursts",
        metavar="DIR",
        help="DIR/NAME/OFFSET.jpg: frames of frame NAME's burst, OFFSET (-2, +1, ...) frames from it; "
        "they refine its labels",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument("--json", action="store_true", help="print a JSON summary as the last stdout line")
    parser.add_argument(
        "--parent-pid", type=int, default=None, help="end when this process ends (the daemon's own children)"
    )


def run(args: argparse.Namespace) -> int:
    from models.detector import DEFAULT_WEIGHTS
    from models.errors import WeightsError
    from models.train.adapt import AdaptConfig, adapt
    from models.weights import load_weights
    from service.cli.frames import check_inputs, iter_frames
    from service.errors import UsageError
    from service.sources.redact import redact_url

    if args.parent_pid is not None:
        from service.adaptation.lifeline import die_with_parent

        die_with_parent(args.parent_pid)
    out = Path(args.out)
    if out.suffix != ".pt":
        raise UsageError(f"--out {out}: expected a .pt weights file name")
    if not out.resolve().parent.is_dir():
        raise UsageError(f"--out {out}: folder does not exist")
    init = Path(args.weights) if args.weights else DEFAULT_WEIGHTS
    try:
        load_weights(init)
    except WeightsError as err:
        raise UsageError(f"--weights: {err}") from None
    if args.every < 1 or args.frames < 1:
        raise UsageError("--every and --frames must be at least 1")
    if not 0.0 <= args.interval <= 3600.0:
        raise UsageError(f"--interval must be in [0, 3600] seconds, got {args.interval}")
    try:
        cfg = AdaptConfig(
            minutes=args.minutes,
            max_frames=args.max_frames,
            holdout=args.holdout,
            min_change=args.min_change,
            threads=args.threads,
            until_ap50=args.until_ap50,
        )
    except ValueError as err:
        raise UsageError(f"--{str(err).split()[0].replace('_', '-')}: {err}") from None
    inputs = check_inputs(args.source)
    frames = iter_frames(
        inputs, every=args.every, frames=args.frames, interval_s=args.interval, prefix_videos=len(inputs) > 1
    )

    bursts = Path(args.bursts) if args.bursts else None
    if bursts is not None and not bursts.is_dir():
        raise UsageError(f"--bursts {bursts}: not a folder")
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="occupancy-adapt-"))
    if args.work and any(work.glob("*/annotations.json")):
        raise UsageError(f"--work {work}: already holds an adaptation; name an empty folder")
    try:
        result = adapt(
            frames,
            init,
            out,
            work,
            cfg,
            sources=[redact_url(s) for s in args.source],
            progress=not args.no_progress,
            bursts=burst_reader(bursts) if bursts is not None else None,
        )
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    b, a = result.before, result.after
    print(
        f"wrote {result.weights}: {result.frames} frames ({result.skipped_duplicates} near-duplicates skipped), "
        f"{result.holdout_frames} held back; agreement with the teacher there: AP50 {b['ap50']:.3f} -> "
        f"{a['ap50']:.3f}, count error {b['count_mae']:.2f} -> {a['count_mae']:.2f} a frame "
        f"(counting threshold {b['conf']:.2f} -> {a['conf']:.2f}); labelling {result.label_seconds / 60:.1f} min, "
        f"fine-tuning {result.train_seconds / 60:.1f} min",
        file=sys.stdout,
    )
    if args.json:
        print(
            json.dumps(
                {
                    "weights": str(result.weights),
                    "frames": result.frames,
                    "before": b,
                    "after": a,
                    "holdout_frames": result.holdout_frames,
                    "skipped_duplicates": result.skipped_duplicates,
                }
            )
        )
    return 0


def burst_reader(folder: Path) -> Callable[[str], list[tuple[int, np.ndarray]]]:
    """``name`` -> ``(offset, [H, W, 3] uint8 BGR)`` for each readable ``folder/name/OFFSET.jpg``
    (``-2.jpg``, ``+1.jpg``; a file that does not read, or whose name is no offset, is left out: it
    only refines a label)."""
    import cv2

    def read(name: str) -> list[tuple[int, np.ndarray]]:
        out = []
        for path in (folder / name).glob("*.jpg"):
            try:
                offset = int(path.stem)
            except ValueError:
                continue
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is not None:
                out.append((offset, image))
        return out

    return read
