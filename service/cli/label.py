"""``occupancy label INPUT... --out DIR``: pseudo-label frames with the fisheye teacher.

Inputs are images, folders, globs, video files (every ``--every``-th frame) or camera URLs
(``--frames`` frames, ``--interval`` seconds apart). Writes a CEPDOF-format dataset that
``occupancy train`` and ``occupancy eval`` read: ``DIR/images/<name>.jpg`` and
``DIR/annotations.json``, each annotation with the teacher's ``score``. Boxes scoring at least
``--conf`` (the teacher's counting threshold by default) are people; those between ``--floor`` and
``--conf`` are kept with ``ignore: 1`` (neither a miss nor a false positive in evaluation, left out of
training), so that the unsure middle is never taught either way. A bad input exits 2 before the
first frame is written; an existing ``annotations.json`` is only replaced with ``--force``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "inputs", nargs="+", metavar="INPUT", help="images, folders, globs, videos or camera URLs"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="dataset folder to write")
    parser.add_argument("--every", type=int, default=1, help="videos: label every N-th frame (1)")
    parser.add_argument("--frames", type=int, default=10, help="camera URLs: frames to take (10)")
    parser.add_argument("--interval", type=float, default=1.0, help="camera URLs: seconds between frames (1)")
    parser.add_argument(
        "--conf", type=float, help="score from which a box is a person (the teacher's counting threshold)"
    )
    parser.add_argument("--floor", type=float, default=0.2, help="lowest score kept, as an ignored box (0.2)")
    parser.add_argument("--force", action="store_true", help="replace an existing DIR/annotations.json")
    parser.add_argument("--json", action="store_true", help="print a JSON summary as the last stdout line")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from models.teacher import TeacherConfig, load_teacher
    from models.teacher.labels import label_frames
    from service.cli.frames import check_inputs, iter_frames
    from service.errors import UsageError

    if args.every < 1:
        raise UsageError(f"--every must be at least 1, got {args.every}")
    if args.frames < 1:
        raise UsageError(f"--frames must be at least 1, got {args.frames}")
    if not 0.0 <= args.interval <= 3600.0:
        raise UsageError(f"--interval must be in [0, 3600] seconds, got {args.interval}")
    if args.conf is not None and not 0.0 < args.conf <= 1.0:
        raise UsageError(f"--conf must be in (0, 1], got {args.conf}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    if (out / "annotations.json").exists() and not args.force:
        raise UsageError(f"--out {out}: already holds annotations.json (give --force to replace it)")
    conf = TeacherConfig().conf_threshold if args.conf is None else args.conf
    if not 0.0 <= args.floor <= conf:
        raise UsageError(f"--floor must be in [0, --conf = {conf:g}], got {args.floor}")
    inputs = check_inputs(args.inputs)
    teacher = load_teacher(conf_threshold=args.floor)  # down to the floor: the ignore band
    frames = iter_frames(
        inputs, every=args.every, frames=args.frames, interval_s=args.interval, prefix_videos=len(inputs) > 1
    )
    total = sum(len(i.images) for i in inputs) or None
    progress = tqdm(frames, total=total, desc="labelling", unit="frame", file=sys.stderr)
    summary = label_frames(teacher, progress, out, conf=conf, floor=args.floor)
    if not summary.frames:
        raise UsageError("no frames to label")
    print(
        f"labelled {summary.frames} frames: {summary.people} people (score >= {conf:g}), "
        f"{summary.ignored} unsure boxes kept as ignored; wrote {summary.annotations}"
    )
    if args.json:
        doc = {**asdict(summary), "annotations": str(summary.annotations)}
        print(json.dumps(doc))
    return 0
