"""``occupancy eval --gt GT --dt DT.json``: score detections with the CEPDOF protocol.

``GT`` is a COCO-style JSON file (CEPDOF, MW-R, synthetic) or a HABBOF folder of per-frame text
files; ``DT.json`` is in the CEPDOF results format (``occupancy detect --json`` writes it). Prints a
table; with ``--json`` stdout's last line is one JSON object (``ap``, ``ap50``, ``ap75``,
``precision``, ``recall``, ``f1``, ``count_mae``, ``count_rmse``, ``count_exact``, ``count_bias``,
``images``, ``gt``, ``dt``, ...; undefined figures are null). A malformed file, or a detection of an
image that is not in the ground truth, exits 2 with one line naming the file and the item.
``--breakdown`` adds recall by person size, by position in the disc and by lighting, with misses
split into loose boxes and people not seen (``models.eval.breakdown``).

``--tracks`` scores tracks instead (``occupancy detect VIDEO --track --json`` output, each result
with a ``track_id``, against ground truth with ``person_id``s): MOTA, IDF1, ID switches and the rest
of ``models.track.MotMetrics`` through motmetrics, matching at rotated IoU ``--iou``; when the ground
truth is a rendered clip with door ``lines`` and true ``crossings``, also the door in/out counts
(``models.track.files``). With ``--json`` the last line has ``mota``, ``idf1``, ``id_switches``, ...
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--gt", required=True, metavar="GT", help="ground truth: COCO-style JSON or HABBOF folder"
    )
    parser.add_argument(
        "--dt", required=True, metavar="DT.json", help="detections in the CEPDOF results format"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last stdout line")
    parser.add_argument(
        "--conf",
        type=float,
        default=0.0,
        help="score threshold for precision/recall/F1 and counts (default 0: every detection in DT.json "
        "counts, since `occupancy detect` already applied its weights' counting threshold)",
    )
    parser.add_argument("--max-dets", type=int, default=100, help="detections kept per image for AP (100)")
    parser.add_argument("--plot", metavar="PR.png", help="write the precision-recall curves as PNG")
    parser.add_argument("--per-image", action="store_true", help="also list counts and errors per image")
    parser.add_argument(
        "--tracks", action="store_true", help="score tracks (MOTA, IDF1, ID switches; door in/out counts)"
    )
    parser.add_argument("--iou", type=float, default=0.5, help="--tracks: least rotated IoU of a match (0.5)")
    parser.add_argument(
        "--window", type=int, default=15, help="--tracks: frames between a true and a counted crossing (15)"
    )
    parser.add_argument(
        "--breakdown",
        action="store_true",
        help="also give recall by person size, radius in the disc and lighting (found/loose/missed)",
    )


def run_tracks(args: argparse.Namespace) -> int:
    """``--tracks``: MOT metrics and door in/out figures."""
    from models.errors import UsageError
    from models.track.files import evaluate_track_files

    if not 0.0 < args.iou <= 1.0:
        raise UsageError(f"--iou: expected a number in (0, 1], got {args.iou}")
    if args.window < 0:
        raise UsageError(f"--window: expected at least 0, got {args.window}")
    metrics, doors = evaluate_track_files(args.gt, args.dt, args.iou, args.window)
    doc = {**metrics.as_dict(), **doors.as_dict()}
    if args.json:
        print(json.dumps(doc, allow_nan=False))
        return 0
    print(f"frames {metrics.frames}, people {metrics.unique_objects}, boxes {metrics.objects}")
    print(f"MOTA  {metrics.mota:.3f}   IDF1 {metrics.idf1:.3f}   ID switches {metrics.id_switches}")
    print(f"MOTP  {metrics.motp:.3f}   precision {metrics.precision:.3f}   recall {metrics.recall:.3f}")
    print(f"misses {metrics.misses}   false positives {metrics.false_positives}   "
          f"mostly tracked {metrics.mostly_tracked}   mostly lost {metrics.mostly_lost}")  # fmt: skip
    if doors.lines:
        share = "n/a" if not doors.crossings else f"{doors.found / doors.crossings:.3f}"
        print(f"door crossings {doors.crossings}: found {doors.found} ({share}), extra {doors.extra}")
        for r in doors.lines:
            print(f"  {r.line}: in {r.dt_in}/{r.gt_in} out {r.dt_out}/{r.gt_out} (counted/true)")
    return 0


def run(args: argparse.Namespace) -> int:
    from models.data.formats import load_dataset, load_detections
    from models.errors import UsageError
    from models.eval import (
        breakdown,
        evaluate,
        format_breakdown,
        format_per_image,
        format_summary,
        load_render_metadata,
        plot_pr,
    )

    if args.tracks:
        return run_tracks(args)
    if not math.isfinite(args.conf):
        raise UsageError(f"--conf: expected a finite number, got {args.conf}")
    if args.max_dets < 1:
        raise UsageError(f"--max-dets: expected at least 1, got {args.max_dets}")
    if args.plot is not None and not Path(args.plot).resolve().parent.is_dir():
        raise UsageError(f"--plot {args.plot}: folder does not exist")

    gt = load_dataset(args.gt)
    detections = load_detections(args.dt)
    result = evaluate(gt, detections, conf=args.conf, max_dets=args.max_dets, dt_source=str(args.dt))
    failures = None
    if args.breakdown:
        found = load_render_metadata(args.gt)
        failures = breakdown(
            gt,
            detections,
            conf=args.conf,
            conditions=found.conditions,
            discs=found.discs,
            visibility=found.visibility,
        )
    if args.plot is not None:
        plot_pr(result, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    if args.json:
        doc = result.summary()
        if args.per_image:
            doc["per_image"] = result.per_image_dicts()
        if failures is not None:
            doc["breakdown"] = failures.summary()
        print(json.dumps(doc, allow_nan=False))
    else:
        if args.per_image:
            print(format_per_image(result))
            print()
        print(format_summary(result))
        if failures is not None:
            print()
            print(format_breakdown(failures))
    return 0
