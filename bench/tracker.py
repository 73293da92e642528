"""``occupancy bench tracker``: the tracker's cost per frame with many people in view.

A synthetic clip: ``--people`` people walking at steady speeds with random turns over a
``--size`` x ``--size`` fisheye image (faster in pixels near the centre, as the lens shows them),
detections jittered by 2 pixels with random scores, 5% of boxes dropped and a few false boxes per
frame. ``Tracker.update`` is timed per frame (wall and thread CPU time) over ``--frames`` frames;
each run reports its median per-frame time, and the figure is the median of ``--runs`` runs. Line and
zone counting on the same tracks are timed alongside.

The appearance cue (unless ``--no-appearance``): each person is painted on a grey frame in two
colours of their own (the two halves of their box), every box's colour descriptor is taken from it
(``models.track.box_colours``, timed: ``descriptors_ms_per_frame``, and per box) and a second tracker
gets them (``tracker_appearance_ms_per_frame``); the painting is not timed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from typing import Any

import numpy as np

from bench.options import add_json, add_runs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--people", type=int, default=50, help="people in view (default 50)")
    parser.add_argument("--frames", type=int, default=200, help="frames per run (default 200)")
    add_runs(parser, 5, "runs (median; default 5)")
    parser.add_argument("--size", type=int, default=2048, help="image side in pixels (default 2048)")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: one core)")
    parser.add_argument(
        "--no-appearance", dest="appearance", action="store_false", help="motion only (no frames painted)"
    )
    add_json(parser, last_line=True)


def _clip(
    rng: np.random.Generator, people: int, frames: int, size: int
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per frame: detections ``[N, 5]``, scores ``[N]`` and each box's person (``-1``: a false box)."""
    c = size / 2.0
    r = rng.uniform(0.1, 0.9, people) * c
    a = rng.uniform(0, 2 * np.pi, people)
    pos = np.c_[c + r * np.cos(a), c + r * np.sin(a)]
    heading = rng.uniform(0, 2 * np.pi, people)
    out = []
    for _ in range(frames):
        heading += rng.normal(0, 0.1, people)
        dist = np.hypot(pos[:, 0] - c, pos[:, 1] - c) / c
        speed = 6.0 * (1.2 - np.clip(dist, 0, 1))  # px per frame: fast at the centre, slow at the rim
        pos += np.c_[np.cos(heading), np.sin(heading)] * speed[:, None]
        off = np.hypot(pos[:, 0] - c, pos[:, 1] - c) > 0.95 * c
        heading[off] += np.pi  # turn back at the rim
        angle = np.degrees(np.arctan2(pos[:, 1] - c, pos[:, 0] - c)) + 90.0
        side = 0.06 * size * (1.1 - 0.5 * np.clip(dist, 0, 1))
        boxes = np.c_[pos + rng.normal(0, 2, pos.shape), side * 0.5, side, angle]
        keep = rng.random(people) > 0.05
        false = np.c_[rng.uniform(0, size, (3, 2)), np.full((3, 2), 0.05 * size), rng.uniform(0, 180, 3)]
        boxes = np.concatenate([boxes[keep], false])
        scores = np.concatenate([rng.uniform(0.3, 0.95, int(keep.sum())), rng.uniform(0.1, 0.55, 3)])
        out.append((boxes, scores, np.concatenate([np.flatnonzero(keep), np.full(3, -1)])))
    return out


def _paint(canvas: np.ndarray, boxes: np.ndarray, who: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """``canvas`` grey with each person's box in their two colours (false boxes: furniture brown)."""
    import cv2

    canvas[:] = 128
    for (cx, cy, w, h, a), k in zip(boxes.tolist(), who.tolist(), strict=True):
        rad = np.radians(a)
        hx, hy = -np.sin(rad), np.cos(rad)
        for half, sign in enumerate((-1.0, 1.0)):
            colour = (60, 90, 120) if k < 0 else tuple(int(v) for v in colours[k, half])
            pts = cv2.boxPoints(((cx + sign * hx * h / 4, cy + sign * hy * h / 4), (w, h / 2), a))
            cv2.fillPoly(canvas, [pts.astype(np.int32)], colour)
    return canvas


def run(args: argparse.Namespace) -> int:
    import torch

    from models.track import Line, LineCounter, Tracker, TrackerConfig, Zone, ZoneCounter, box_colours

    if args.threads:
        torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    clip = _clip(rng, args.people, args.frames, args.size)
    colours = rng.integers(0, 256, (args.people, 2, 3))
    canvas = np.empty((args.size, args.size, 3), np.uint8) if args.appearance else None
    s = float(args.size)
    wall_runs, cpu_runs, count_runs = [], [], []
    desc_runs, per_box_runs, app_runs = [], [], []
    tracks_seen = app_seen = 0
    for _ in range(args.runs + 1):  # the first run warms up
        tracker = Tracker(TrackerConfig.for_image(args.size, args.size))
        line = LineCounter(Line("door", (0.2 * s, 0.5 * s), (0.8 * s, 0.5 * s)))
        zone = ZoneCounter(
            Zone(
                "desk",
                polygon=((0.1 * s, 0.1 * s), (0.5 * s, 0.1 * s), (0.5 * s, 0.5 * s), (0.1 * s, 0.5 * s)),
            )
        )
        wall, cpu, counting = [], [], []
        app_tracker = Tracker(TrackerConfig.for_image(args.size, args.size))
        desc_t, per_box, app_t = [], [], []
        for f, (boxes, scores, who) in enumerate(clip):
            t0, c0 = time.perf_counter(), time.thread_time()
            result = tracker.update(boxes, scores)
            cpu.append(time.thread_time() - c0)
            wall.append(time.perf_counter() - t0)
            t1 = time.perf_counter()
            ids, xy = result.ids, result.boxes[:, :2]
            line.update(ids, xy)
            zone.update(ids, xy, f / 10.0)
            counting.append(time.perf_counter() - t1)
            if canvas is not None:
                image = _paint(canvas, boxes, who, colours)
                t2 = time.perf_counter()
                desc = box_colours(image, boxes)
                desc_t.append(time.perf_counter() - t2)
                per_box.append(desc_t[-1] / max(len(boxes), 1))
                t3 = time.perf_counter()
                app_tracker.update(boxes, scores, desc)
                app_t.append(time.perf_counter() - t3)
        tracks_seen = tracker._next_id - 1
        app_seen = app_tracker._next_id - 1
        wall_runs.append(statistics.median(wall))
        cpu_runs.append(statistics.median(cpu))
        count_runs.append(statistics.median(counting))
        if canvas is not None:
            desc_runs.append(statistics.median(desc_t))
            per_box_runs.append(statistics.median(per_box))
            app_runs.append(statistics.median(app_t))
    wall_ms = statistics.median(wall_runs[1:]) * 1e3
    cpu_ms = statistics.median(cpu_runs[1:]) * 1e3
    count_ms = statistics.median(count_runs[1:]) * 1e3
    load = os.getloadavg()[0]
    doc: dict[str, Any] = {
        "people": args.people,
        "frames": args.frames,
        "runs": args.runs,
        "size": args.size,
        "tracker_ms_per_frame": round(wall_ms, 3),
        "tracker_cpu_ms_per_frame": round(cpu_ms, 3),
        "line_and_zone_ms_per_frame": round(count_ms, 3),
        "track_ids_issued": tracks_seen,
        "load_average": round(load, 2),
    }
    if canvas is not None:
        desc_ms = statistics.median(desc_runs[1:]) * 1e3
        box_us = statistics.median(per_box_runs[1:]) * 1e6
        app_ms = statistics.median(app_runs[1:]) * 1e3
        doc.update({
            "descriptors_ms_per_frame": round(desc_ms, 3),
            "descriptor_us_per_box": round(box_us, 2),
            "tracker_appearance_ms_per_frame": round(app_ms, 3),
            "track_ids_issued_appearance": app_seen,
        })  # fmt: skip
    print(f"tracker, {args.people} people, {args.size}x{args.size}, median of {args.runs} runs x {args.frames} frames "
          f"(load average {load:.1f}):")  # fmt: skip
    print(f"  Tracker.update           {wall_ms:8.3f} ms/frame wall   {cpu_ms:8.3f} ms/frame CPU")
    print(f"  one line + one zone      {count_ms:8.3f} ms/frame wall")
    print(f"  track ids issued per run {tracks_seen} (people: {args.people})")
    if canvas is not None:
        print(f"  box_colours              {desc_ms:8.3f} ms/frame wall   ({box_us:.1f} us per box)")
        print(f"  Tracker.update + colours {app_ms:8.3f} ms/frame wall   (ids issued {app_seen})")
    if args.json:
        print(json.dumps(doc))
    return 0
