"""``occupancy detect IMAGE...``: people in images, folders or videos, printed, as CEPDOF results JSON, or drawn.

With ``--json`` stdout is one JSON list in the CEPDOF results format
``[{"image_id": "<file stem>", "bbox": [cx, cy, w, h, deg], "score": s}, ...]``; a video's frames are
``frame_NNNNNN`` (``service.cli.frames``). ``--draw DIR`` writes each image with its rotated boxes and
count to ``DIR/<name>.jpg``. ``--detector teacher`` runs the COCO-trained rotate-and-detect teacher
(``models.teacher``) instead of the SARM model, with the same output. An unreadable input stops the
run before anything is printed (exit 2, one line).

``--track`` runs the frames, in order, through one ``models.track.Tracker`` (a video, or a folder of a
camera's images): each result then has an integer ``track_id`` and only boxes in confirmed tracks are
given, each as its track's box (filtered centre, smoothed sides; ``models.track.tracker_thresholds``: the detector then keeps boxes down to a lower score for the
tracker's second association stage; the counting threshold stays the confident one).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "images",
        nargs="+",
        metavar="IMAGE",
        help="image files (JPEG, PNG, ...), folders, globs or video files",
    )
    add_detector_arguments(parser)
    parser.add_argument("--every", type=int, default=1, help="videos: every N-th frame (1)")
    parser.add_argument("--json", action="store_true", help="print one JSON list (CEPDOF results format)")
    parser.add_argument("--draw", metavar="DIR", help="write annotated images to DIR")
    parser.add_argument(
        "--track", action="store_true", help="track people across the frames: each result gets a track_id"
    )
    parser.add_argument(
        "--no-appearance",
        dest="appearance",
        action="store_false",
        help="with --track: motion only (no colour descriptors of the boxes for the tracker)",
    )


def add_detector_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that choose and tune a detector (shared by ``detect`` and ``label``)."""
    parser.add_argument(
        "--detector",
        choices=("auto", "sarm", "teacher"),
        default="sarm",
        help="sarm: the SARM rotated-YOLO weights (default); teacher: the COCO rotate-and-detect teacher; "
        "auto: SARM when --weights is an adaptation whose held-back agreement with the teacher passes "
        "model.auto's bar, else the teacher",
    )
    parser.add_argument(
        "--weights", help="SARM weights file (.pt or exported .onnx); default: the bundled weights"
    )
    parser.add_argument("--conf", type=float, help="confidence (counting) threshold; default: the weights'")
    parser.add_argument("--nms", type=float, help="ONMS rotated-IoU threshold; default: the weights'")
    parser.add_argument(
        "--input-size", type=int, help="network input size, a multiple of 32; default: the weights'"
    )
    parser.add_argument("--backend", choices=("torch", "onnxruntime"), default=None, help="inference backend")
    parser.add_argument(
        "--mask-disc", action="store_true", help="black out everything outside the fisheye disc"
    )
    parser.add_argument(
        "--box-merge",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="refit each kept box to the candidates ONMS suppressed for it (default on; same count)",
    )
    parser.add_argument(
        "--radial-angles",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="boxes away from the fisheye centre take the radial angle (default on; off for "
        "overhead cameras that are not fisheye)",
    )


def _draw(image: Any, boxes: Any, count: int) -> Any:
    """A copy of the BGR ``image`` with the ``[N, 5]`` ``boxes`` and the count drawn on it."""
    import cv2
    import numpy as np
    import numpy.typing as npt
    import torch

    from models.boxes import box_corners

    out = image.copy()
    if len(boxes):
        corners: npt.NDArray[np.float32] = box_corners(
            torch.from_numpy(np.asarray(boxes, dtype=np.float32))
        ).numpy()
        quads: npt.NDArray[np.int32] = np.round(corners).astype(np.int32)  # [N, 4, 2]
        polys = list(quads)  # one [4, 2] int32 array a box
        thickness = max(2, round(max(image.shape[:2]) / 500))
        cv2.polylines(out, polys, isClosed=True, color=(0, 255, 0), thickness=thickness, lineType=cv2.LINE_AA)
        for quad in quads.tolist():  # mark the head end (the first edge, top of the upright box)
            (x0, y0), (x1, y1) = quad[0], quad[1]
            cv2.line(out, (x0, y0), (x1, y1), (0, 0, 255), thickness, cv2.LINE_AA)
    scale = max(image.shape[:2]) / 800
    cv2.putText(
        out, f"{count} people", (10, int(40 * scale)), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 255, 255), 2
    )
    return out


def auto_choice(weights: str | None) -> str:
    """``--detector auto``: ``"sarm"`` when ``weights`` is an adapted file that passed the default
    ``model.auto`` bar on its held-back frames, else ``"teacher"`` (said on stderr)."""
    from service.adaptation.site import held_back_agreement
    from service.config.model import AutoConfig
    from service.counting import passes

    agreement = held_back_agreement(Path(weights)) if weights else None
    if agreement is not None and passes(agreement, AutoConfig()):
        return "sarm"
    why = "no --weights" if not weights else f"{weights} has not passed the agreement bar on a camera"
    print(f"--detector auto: counting with the teacher ({why})", file=sys.stderr)
    return "teacher"


def make_detector(args: argparse.Namespace) -> Any:
    """The detector the options name (``models.load_detector`` or ``models.load_teacher``);
    ``UsageError`` for options that do not fit it."""
    from service.errors import UsageError

    if args.conf is not None and not 0.0 <= args.conf <= 1.0:
        raise UsageError(f"--conf must be in [0, 1], got {args.conf}")
    if args.nms is not None and not 0.0 < args.nms <= 1.0:
        raise UsageError(f"--nms must be in (0, 1], got {args.nms}")
    if args.detector == "auto":
        args.detector = auto_choice(args.weights)
    if args.detector == "teacher":
        from models.teacher import load_teacher

        given = [f"--{n.replace('_', '-')}" for n in ("weights", "input_size", "backend") if getattr(args, n)]
        if args.mask_disc:
            given.append("--mask-disc")
        if given:
            raise UsageError(f"{', '.join(given)}: not options of --detector teacher")
        return load_teacher(args.conf, args.nms, box_merge=args.box_merge)
    from models.detector import load_detector

    if args.input_size is not None and (args.input_size <= 0 or args.input_size % 32):
        raise UsageError(f"--input-size must be a positive multiple of 32, got {args.input_size}")
    backend = args.backend or ("onnxruntime" if str(args.weights or "").endswith(".onnx") else "torch")
    return load_detector(
        args.weights,
        input_size=args.input_size,
        backend=backend,
        conf_threshold=args.conf,
        nms_threshold=args.nms,
        mask_disc=args.mask_disc,
        box_merge=args.box_merge,
        radial_angles=args.radial_angles,
    )


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from service.cli.frames import check_inputs, iter_frames
    from service.errors import UsageError

    if args.every < 1:
        raise UsageError(f"--every must be at least 1, got {args.every}")
    inputs = check_inputs(args.images)
    detector = make_detector(args)
    draw_dir = Path(args.draw) if args.draw else None
    if draw_dir is not None:
        draw_dir.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, object]] = []
    lines: list[str] = []
    tracker = None
    if args.track:  # the daemon's thresholds: boxes down to the tracker's low score (scoring_for)
        from service.pipeline.scoring import scoring_for, tracking_scores

        scoring = scoring_for(detector, tracking=True)
        detector = scoring.detector
        thresholds = tracking_scores(scoring.count_threshold, low_stage=scoring.low_stage)
    for name, image in iter_frames(inputs, every=args.every, prefix_videos=len(inputs) > 1):
        found = detector.detect(image)
        if args.track:
            from models.track import Tracker, TrackerConfig

            if tracker is None:
                height, width = image.shape[:2]
                tracker = Tracker(TrackerConfig.for_image(width, height, **thresholds))
            desc = None
            if args.appearance and tracker.config.uses_appearance:
                from models.track import box_colours

                desc = box_colours(image, np.asarray(found.boxes, dtype=np.float64))
            tracked = tracker.update(found.boxes, found.scores, desc).tracks  # confirmed, seen in this frame
            found = type(found)(
                boxes=np.array([t.box for t in tracked], dtype=np.float32).reshape(-1, 5),
                scores=np.array([t.score for t in tracked], dtype=np.float32),
            )
            for t in tracked:  # the track's box: filtered centre, smoothed sides
                results.append({"image_id": name, "bbox": [round(float(v), 2) for v in t.box],
                                "score": round(t.score, 4), "track_id": t.track_id})  # fmt: skip
        else:
            for box, score in zip(found.boxes.tolist(), found.scores.tolist(), strict=True):
                results.append(
                    {"image_id": name, "bbox": [round(v, 2) for v in box], "score": round(score, 4)}
                )
        lines.append(f"{name}: {len(found)} people")
        if draw_dir is not None:
            out = draw_dir / f"{name}.jpg"
            if not cv2.imwrite(str(out), _draw(image, found.boxes, len(found))):
                raise UsageError(f"{out}: cannot write the annotated image")
    if args.json:
        json.dump(results, sys.stdout)
        sys.stdout.write("\n")
    else:
        print("\n".join(lines))
    return 0
