"""``occupancy eval --gt GT --dt DT.json``: score detections with the CEPDOF protocol.

``GT`` is a COCO-style JSON file (CEPDOF, MW-R, synthetic) or a HABBOF folder of per-frame text
files; ``DT.json`` is in the CEPDOF results format (``occupancy detect --json`` writes it). Prints a
table; with ``--json`` stdout's last line is one JSON object (``ap``, ``ap50``, ``ap75``,
``precision``, ``recall``, ``f1``, ``count_mae``, ``count_rmse``, ``count_exact``, ``count_bias``,
``images``, ``gt``, ``dt``, ...; undefined figures are null). A malformed file, or a detection of an
image that is not in the ground truth, exits 2 with one line naming the file and the item.
``--breakdown`` adds recall by person size, by position in the disc and by lighting, with misses
split into loose boxes and people not seen (``models.eval.breakdown``).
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
        "--breakdown",
        action="store_true",
        help="also give recall by person size, radius in the disc and lighting (found/loose/missed)",
    )


def run(args: argparse.Namespace) -> int:
    from models.data.formats import load_dataset, load_detections
    from models.eval import (
        breakdown,
        evaluate,
        format_breakdown,
        format_per_image,
        format_summary,
        load_render_metadata,
        plot_pr,
    )
    from service.errors import UsageError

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
