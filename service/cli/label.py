"""``occupancy label INPUT... --out DIR``: pseudo-label frames with the fisheye teacher.

Inputs are images, folders, globs, video files (every ``--every``-th frame) or camera URLs
(``--frames`` frames, ``--interval`` seconds apart). Writes a CEPDOF-format dataset that
``occupancy train`` and ``occupancy eval`` read: ``DIR/images/<name>.jpg`` and
``DIR/annotations.json``, each annotation with the teacher's ``score``. Boxes scoring at least
``--conf`` (the teacher's counting threshold by default) are people; those between ``--floor`` and
``--conf`` are kept with ``ignore: 1`` (neither a miss nor a false positive in evaluation, left out of
training), so that the unsure middle is never taught either way. A bad input exits 2 before the
first frame is written; an existing ``annotations.json`` is only replaced with ``--force``.

``--burst N`` labels bursts of N consecutive frames instead (a burst starting every ``--every``-th
frame of a folder or video, or ``--frames`` bursts ``--interval`` seconds apart from a camera) and
refines each burst's boxes across its frames with the tracker (``models.teacher.refine``): a person
tracked in at least ``--fill-fraction`` of a burst's frames gets a box, marked ``source: filled``,
in the frames where the teacher missed them; a box seen in one frame only is dropped; every box
takes its track's mean score (``--own-scores``: its own) before the bands above apply. docs/LABELS.md
has what this does to the labels' AP on real frames.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from models.teacher.labels import FrameDetector, LabelSummary
    from service.cli.frames import FrameInput


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "inputs", nargs="+", metavar="INPUT", help="images, folders, globs, videos or camera URLs"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="dataset folder to write")
    parser.add_argument(
        "--every",
        type=int,
        help="videos: label every N-th frame (1); with --burst, folders and videos: a burst every N-th "
        "frame (--burst: back to back)",
    )
    parser.add_argument(
        "--frames", type=int, default=10, help="camera URLs: frames to take, or bursts with --burst (10)"
    )
    parser.add_argument(
        "--interval", type=float, default=1.0, help="camera URLs: seconds between frames, or bursts (1)"
    )
    parser.add_argument(
        "--burst",
        type=int,
        default=1,
        help="label bursts of N consecutive frames, refined across each burst with the tracker (1: off)",
    )
    parser.add_argument(
        "--fill-fraction",
        type=float,
        help="with --burst: a person tracked in at least this share of a burst's frames is filled in "
        "where missed (0.6)",
    )
    parser.add_argument(
        "--conf", type=float, help="score from which a box is a person (the teacher's counting threshold)"
    )
    parser.add_argument(
        "--own-scores",
        action="store_true",
        help="with --burst: boxes keep their own scores rather than their track's mean (fills take the mean)",
    )
    parser.add_argument("--floor", type=float, default=0.2, help="lowest score kept, as an ignored box (0.2)")
    parser.add_argument("--force", action="store_true", help="replace an existing DIR/annotations.json")
    parser.add_argument("--json", action="store_true", help="print a JSON summary as the last stdout line")


def run(args: argparse.Namespace) -> int:
    from models.teacher import load_teacher
    from service.cli.frames import check_inputs

    every, conf = _checked(args)
    inputs = check_inputs(args.inputs)
    teacher = load_teacher(conf_threshold=args.floor)  # down to the floor: the ignore band
    summary = _label(args, teacher, inputs, every, conf)
    if not summary.frames:
        from service.errors import UsageError

        raise UsageError("no frames to label")
    refined = f"; {summary.filled} boxes filled in, {summary.dropped} one-frame boxes dropped"
    print(
        f"labelled {summary.frames} frames: {summary.people} people (score >= {conf:g}), "
        f"{summary.ignored} unsure boxes kept as ignored{refined if args.burst > 1 else ''}; "
        f"wrote {summary.annotations}"
    )
    if args.json:
        doc = {**asdict(summary), "annotations": str(summary.annotations)}
        print(json.dumps(doc))
    return 0


def _checked(args: argparse.Namespace) -> tuple[int, float]:
    """``--every`` (its default: 1, or back-to-back bursts) and ``--conf`` (its default: the
    teacher's); ``UsageError`` for a bad option or ``--out``."""
    from models.teacher import TeacherConfig
    from service.errors import UsageError

    if args.burst < 1:
        raise UsageError(f"--burst must be at least 1, got {args.burst}")
    every = (args.burst if args.burst > 1 else 1) if args.every is None else args.every
    if every < 1:
        raise UsageError(f"--every must be at least 1, got {every}")
    if every < args.burst:
        raise UsageError(f"--every must be at least --burst ({args.burst}), got {every}")
    if args.fill_fraction is not None and not 0.0 < args.fill_fraction <= 1.0:
        raise UsageError(f"--fill-fraction must be in (0, 1], got {args.fill_fraction}")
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
    return every, conf


def _label(
    args: argparse.Namespace, teacher: FrameDetector, inputs: list[FrameInput], every: int, conf: float
) -> LabelSummary:
    """Label the inputs frame by frame, or burst by burst and refined (``--burst``); the summary.
    An input that gives no frame is a ``UsageError``. The progress bar shows on a terminal only, so
    an error is one line on stderr."""
    from tqdm import tqdm

    from models.teacher.labels import label_bursts, label_frames
    from models.teacher.refine import RefineConfig
    from service.cli.bursts import each_yields, iter_bursts
    from service.cli.frames import iter_frames

    out, several = Path(args.out), len(inputs) > 1
    if args.burst == 1:
        frames = each_yields(
            inputs,
            lambda i: iter_frames(
                [i], every=every, frames=args.frames, interval_s=args.interval, prefix_videos=several
            ),
        )
        total = sum(len(i.images) for i in inputs) or None
        progress = tqdm(frames, total=total, desc="labelling", unit="frame", file=sys.stderr, disable=None)
        return label_frames(teacher, progress, out, conf=conf, floor=args.floor)
    bursts = each_yields(
        inputs,
        lambda i: iter_bursts(
            [i],
            burst=args.burst,
            every=every,
            count=args.frames,
            interval_s=args.interval,
            prefix_videos=several,
        ),
    )
    fraction = {} if args.fill_fraction is None else {"min_fraction": args.fill_fraction}
    refine = RefineConfig(rescore=not args.own_scores, **fraction)
    progress = tqdm(bursts, desc="labelling", unit="burst", file=sys.stderr, disable=None)
    return label_bursts(teacher, progress, out, conf=conf, floor=args.floor, refine=refine)
