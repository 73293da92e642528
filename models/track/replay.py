"""Track saved detections, or jittered ground truth, offline (as ``occupancy detect --track`` would).

``python -m models.track.replay GT.json --out DT.json [--detections RAW.json | --jitter PX]``:

* ``--detections RAW.json``: boxes from ``occupancy detect VIDEO --conf LOW --json`` (saved once at
  the tracker's low-score threshold), fed frame by frame to ``Tracker`` with
  ``tracker_thresholds(--count-threshold)``, so tracker settings can be compared without running the
  detector again.
* ``--jitter PX`` (default): every true box's centre moved by Gaussian noise of ``PX`` pixels per
  axis, its sides scaled by 1 +- 5% and turned by a few degrees, ``--drop`` of boxes dropped, scores
  uniform in ``[0.5, 1]``: the tracker's own share of the error, without the detector's.

The tracker's colour cue (``TrackerConfig.appearance_lost_gate``, on by default): the clip's frames
are decoded (``--video``, default the ground truth's ``.mp4`` next to it; PyAV) and each box's
descriptor (``models.track.appearance.box_colours``) is taken from its frame, as ``occupancy detect
--track`` and the daemon do; ``--no-appearance``: motion only, no frame decoded. ``--lost-gate`` and
``--appearance-weight`` override the two settings.

The results are written in the ``occupancy detect --track --json`` format (each track's box, with
``track_id``); score them with ``occupancy eval --tracks --gt GT.json --dt DT.json``. ``GT.json``
gives the frame order and image size.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from models.data.formats import Dataset, load_dataset, load_detections
from models.track.appearance import box_colours
from models.track.files import gt_tracks
from models.track.tracker import Tracker, TrackerConfig, tracker_thresholds

Frames = Iterator[tuple[str | int, np.ndarray, np.ndarray]]
"""``(image_id, boxes [N, 5], scores [N])`` per frame."""


def jittered_frames(dataset: Dataset, jitter_px: float = 3.0, drop: float = 0.0, seed: int = 0) -> Frames:
    """``dataset``'s true boxes per frame with noise (see the module docstring)."""
    rng = np.random.default_rng(seed)
    for image, (_ids, boxes) in zip(dataset.images, gt_tracks(dataset), strict=True):
        n = len(boxes)
        noisy = boxes.copy()
        noisy[:, :2] += rng.normal(0.0, jitter_px, (n, 2))
        noisy[:, 2:4] *= rng.uniform(0.95, 1.05, (n, 2))
        noisy[:, 4] += rng.normal(0.0, 3.0, n)
        keep = rng.random(n) >= drop
        yield image.id, noisy[keep], rng.uniform(0.5, 1.0, int(keep.sum()))


def saved_frames(dataset: Dataset, path: str) -> Frames:
    """Detections from a CEPDOF results file, per frame of ``dataset`` (frames without any: empty)."""
    by_image: dict[object, list[tuple[np.ndarray, float]]] = {}
    for d in load_detections(path):
        by_image.setdefault(d.image_id, []).append((d.bbox, d.score))
    for image in dataset.images:
        rows = by_image.get(image.id, [])
        boxes = np.array([b for b, _ in rows], dtype=np.float64).reshape(-1, 5)
        yield image.id, boxes, np.array([s for _, s in rows], dtype=np.float64)


def video_images(path: str | Path) -> Iterator[np.ndarray]:
    """The frames of a video, in order, as ``[H, W, 3]`` uint8 BGR arrays (PyAV)."""
    import av

    with av.open(str(path)) as container:
        for frame in container.decode(video=0):
            yield frame.to_ndarray(format="bgr24")


def track_frames(
    frames: Frames, config: TrackerConfig, images: Iterable[np.ndarray] | None = None
) -> list[dict[str, object]]:
    """Run ``frames`` through one ``Tracker`` -> results with ``track_id`` (confirmed tracks seen).

    ``images``: the frames' pictures (BGR, same order), to give the tracker each box's colour
    descriptor; None: motion only."""
    tracker = Tracker(config)
    out: list[dict[str, object]] = []
    pictures = iter(images) if images is not None else None
    centre = config.motion.centre
    for image_id, boxes, scores in frames:
        desc = None
        if pictures is not None:
            picture = next(pictures, None)
            if picture is None:
                raise ValueError(f"the video has fewer frames than the ground truth (at {image_id!r})")
            desc = box_colours(picture, boxes, centre=centre)
        for t in tracker.update(boxes, scores, desc).tracks:
            out.append({"image_id": image_id, "bbox": [round(float(v), 2) for v in t.box],
                        "score": round(t.score, 4), "track_id": t.track_id})  # fmt: skip
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m models.track.replay", description=__doc__.split("\n")[0])
    parser.add_argument("gt", help="the clip's ground truth (frame order and image size)")
    parser.add_argument("--out", required=True, help="where to write the tracked results (JSON)")
    parser.add_argument("--detections", help="saved detections to track (else: jittered ground truth)")
    parser.add_argument(
        "--count-threshold", type=float, default=0.2, help="detector's counting threshold (0.2)"
    )
    parser.add_argument("--jitter", type=float, default=3.0, help="centre noise, pixels (default 3)")
    parser.add_argument("--drop", type=float, default=0.0, help="share of true boxes dropped (default 0)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the jitter")
    parser.add_argument("--video", help="the clip's video, for the colour cue (default: GT.json -> GT.mp4)")
    parser.add_argument(
        "--no-appearance", dest="appearance", action="store_false", help="motion only (no colour cue)"
    )
    parser.add_argument("--lost-gate", type=float, help="TrackerConfig.appearance_lost_gate")
    parser.add_argument("--appearance-weight", type=float, help="TrackerConfig.appearance_weight")
    parser.add_argument("--appearance-overlap", type=float, help="TrackerConfig.appearance_overlap")
    args = parser.parse_args(argv)
    dataset = load_dataset(args.gt)
    width = (dataset.images[0].width if dataset.images else 0) or 608
    height = (dataset.images[0].height if dataset.images else 0) or width
    if args.detections:
        config = TrackerConfig.for_image(width, height, **tracker_thresholds(args.count_threshold))
        frames = saved_frames(dataset, args.detections)
    else:
        config = TrackerConfig.for_image(width, height)
        frames = jittered_frames(dataset, args.jitter, args.drop, args.seed)
    if args.lost_gate is not None:
        config = dataclasses.replace(config, appearance_lost_gate=args.lost_gate)
    if args.appearance_weight is not None:
        config = dataclasses.replace(config, appearance_weight=args.appearance_weight)
    if args.appearance_overlap is not None:
        config = dataclasses.replace(config, appearance_overlap=args.appearance_overlap)
    images = None
    if args.appearance and config.uses_appearance:
        video = Path(args.video or Path(args.gt).with_suffix(".mp4"))
        if not video.is_file():
            parser.error(f"no video {video} for the colour cue (give --video, or --no-appearance)")
        images = video_images(video)
    results = track_frames(frames, config, images)
    with open(args.out, "w") as f:
        json.dump(results, f)
    print(f"wrote {len(results)} tracked boxes to {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
