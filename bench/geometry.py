"""``occupancy bench geometry``: rotated IoU and ONMS against a shapely polygon loop.

Two workloads, each timed as the median of ``--runs`` runs (wall clock and process CPU time), with
shapely doing the same work in the same process as the baseline:

* **IoU 1000 x 1000**: 1000 person-sized boxes spread over a 2048 x 2048 fisheye image against 1000
  jittered copies (as evaluation matches detections with ground truth). The shapely loop computes
  the same pairs: those passing the same bounding-circle test (vectorised in numpy, so the baseline
  is not charged for a million Python iterations of pairs that cannot overlap).
* **ONMS of 2000 candidates**: a crowded frame before NMS, 91 people with about 22 jittered
  candidates each, IoU threshold 0.45. Baselines: Algorithm 1 as a plain shapely loop (each box
  against every kept box), and the same loop skipping pairs whose bounding circles are apart.

The public ops run their numpy kernels on CPU tensors; their torch kernels (used on other devices)
are timed on the same CPU for comparison. Speed-ups are given from wall and from CPU time (on a
loaded machine the CPU ratio is the steadier one); the load average is printed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

from bench.options import add_json, add_runs

IMAGE_SIZE = 2048
ONMS_THRESHOLD = 0.45


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_runs(parser, 5, "timed runs per measurement (median; default 5)")
    parser.add_argument(
        "--baseline-runs", type=int, default=3, help="timed runs of the shapely loops (default 3)"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed of the scenes")
    parser.add_argument(
        "--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)"
    )
    add_json(parser, last_line=True)


def _median_seconds(fn: Callable[[], object], runs: int) -> tuple[float, float]:
    """Median wall-clock and median process CPU seconds of ``fn`` over ``runs`` runs (after a warm-up).

    On a shared machine the wall clock includes time spent waiting for a core; the CPU time of a
    single-threaded run does not, so both are reported.
    """
    fn()  # warm-up
    wall, cpu = [], []
    for _ in range(runs):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - start_cpu)
        wall.append(time.perf_counter() - start)
    return statistics.median(wall), statistics.median(cpu)


def person_boxes(count: int, generator: Any) -> Any:
    """``[count, 5]`` float32 person-like boxes inside the fisheye circle, turned radially."""
    import torch

    from models.boxes import radial_angle

    radius = IMAGE_SIZE / 2 * 0.95 * torch.sqrt(torch.rand(count, generator=generator))
    phi = torch.rand(count, generator=generator) * 2 * math.pi
    cx = IMAGE_SIZE / 2 + radius * torch.cos(phi)
    cy = IMAGE_SIZE / 2 + radius * torch.sin(phi)
    w = 50 + 40 * torch.rand(count, generator=generator)
    h = w * (1.6 + 0.8 * torch.rand(count, generator=generator))
    angle = radial_angle(cx, cy, IMAGE_SIZE / 2, IMAGE_SIZE / 2)
    return torch.stack([cx, cy, w, h, angle], dim=1)


def jitter(boxes: Any, copies: int, generator: Any) -> Any:
    """``[N, 5]`` -> ``[N * copies, 5]`` candidates around each box (centre, size, angle jitter)."""
    import torch

    base = boxes.repeat_interleave(copies, dim=0)
    noise = torch.randn(base.shape, generator=generator)
    out = base.clone()
    out[:, 0:2] += noise[:, 0:2] * 0.08 * base[:, 2:3]
    out[:, 2:4] *= 1 + 0.08 * noise[:, 2:4]
    out[:, 4] += 6 * noise[:, 4]
    return out


def _polygons(boxes: Any) -> list[Any]:
    from shapely.geometry import Polygon

    from models.boxes import box_corners

    return [Polygon(c) for c in box_corners(boxes.double()).tolist()]


def shapely_iou_loop(a: Any, b: Any) -> Any:
    """The baseline for IoU: shapely on the pairs passing the bounding-circle test -> ``[N, M]``."""
    import numpy as np

    pa, pb = _polygons(a), _polygons(b)
    an, bn = a.double().numpy(), b.double().numpy()
    ra, rb = 0.5 * np.hypot(an[:, 2], an[:, 3]), 0.5 * np.hypot(bn[:, 2], bn[:, 3])
    dist2 = (an[:, None, 0] - bn[None, :, 0]) ** 2 + (an[:, None, 1] - bn[None, :, 1]) ** 2
    out = np.zeros((len(pa), len(pb)))
    for i, j in zip(*np.nonzero(dist2 <= (ra[:, None] + rb[None, :]) ** 2), strict=True):
        p, q = pa[i], pb[j]
        inter = p.intersection(q).area
        union = p.area + q.area - inter
        out[i, j] = inter / union if union > 0 else 0.0
    return out


def shapely_onms_loop(boxes: Any, scores: Any, threshold: float, circle_filter: bool) -> list[int]:
    """The baseline for ONMS: Algorithm 1 as a Python loop over shapely polygons."""
    polys = _polygons(boxes)
    order = sorted(range(len(polys)), key=lambda i: -float(scores[i]))
    centres = boxes[:, :2].double().tolist()
    radii = (0.5 * (boxes[:, 2].double() ** 2 + boxes[:, 3].double() ** 2).sqrt()).tolist()
    kept: list[int] = []
    for i in order:
        p = polys[i]
        suppressed = False
        for k in kept:
            if circle_filter:
                dx, dy = centres[i][0] - centres[k][0], centres[i][1] - centres[k][1]
                if dx * dx + dy * dy > (radii[i] + radii[k]) ** 2:
                    continue
            q = polys[k]
            inter = p.intersection(q).area
            union = p.area + q.area - inter
            if union > 0 and inter / union >= threshold:
                suppressed = True
                break
        if not suppressed:
            kept.append(i)
    return kept


def run(args: argparse.Namespace) -> int:
    try:
        import shapely  # noqa: F401 - the baseline needs it
    except ImportError:
        from models.errors import UsageError

        raise UsageError("bench geometry: shapely is needed for the baseline (pip install shapely)") from None
    import torch

    from models.iou import _torch_rotated_iou, rotated_iou
    from models.nms import _torch_onms, onms

    if args.runs < 1 or args.baseline_runs < 1 or (args.threads is not None and args.threads < 1):
        from models.errors import UsageError

        raise UsageError("bench geometry: --runs, --baseline-runs and --threads must be at least 1")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    generator = torch.Generator().manual_seed(args.seed)
    truth = person_boxes(1000, generator)
    found = jitter(truth, 1, generator)
    people = person_boxes(91, generator)
    candidates = jitter(people, 22, generator)[:2000]
    scores = torch.rand(candidates.shape[0], generator=generator)

    kept = onms(candidates, scores, ONMS_THRESHOLD)
    reference = shapely_onms_loop(candidates, scores, ONMS_THRESHOLD, circle_filter=True)
    agree = kept.tolist() == reference
    iou_ours = rotated_iou(truth.double(), found.double()).numpy()
    iou_error = float(abs(iou_ours - shapely_iou_loop(truth, found)).max())

    rows: list[tuple[str, str, float, float]] = []
    cpu_seconds: dict[str, float] = {}

    def measure(name: str, impl: str, fn: Callable[[], object], runs: int) -> float:
        wall, cpu = _median_seconds(fn, runs)
        rows.append((name, impl, wall, cpu))
        cpu_seconds[f"{name}|{impl}"] = cpu
        return wall

    load_before = os.getloadavg()[0]
    iou32 = measure("iou 1000x1000", "rotated_iou float32", lambda: rotated_iou(truth, found), args.runs)
    t64, f64 = truth.double(), found.double()
    iou64 = measure("iou 1000x1000", "rotated_iou float64", lambda: rotated_iou(t64, f64), args.runs)
    iou_torch = measure(
        "iou 1000x1000", "torch kernel float32", lambda: _torch_rotated_iou(truth, found), args.runs
    )
    iou_base = measure(
        "iou 1000x1000", "shapely loop", lambda: shapely_iou_loop(truth, found), args.baseline_runs
    )
    nms32 = measure("onms 2000", "onms float32", lambda: onms(candidates, scores, ONMS_THRESHOLD), args.runs)
    rank = torch.sort(scores, descending=True, stable=True).indices
    nms_torch = measure(
        "onms 2000",
        "torch kernel float32",
        lambda: _torch_onms(candidates, rank, ONMS_THRESHOLD),
        args.runs,
    )
    nms_base = measure(
        "onms 2000",
        "shapely loop",
        lambda: shapely_onms_loop(candidates, scores, ONMS_THRESHOLD, circle_filter=False),
        args.baseline_runs,
    )
    nms_base_filtered = measure(
        "onms 2000",
        "shapely loop + circle filter",
        lambda: shapely_onms_loop(candidates, scores, ONMS_THRESHOLD, circle_filter=True),
        args.baseline_runs,
    )

    load = 0.5 * (load_before + os.getloadavg()[0])
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; medians of {args.runs} runs "
        f"(shapely: {args.baseline_runs}); load average {load:.1f} on {os.cpu_count()} CPUs"
    )
    print(f"{'workload':<16}{'implementation':<32}{'wall ms':>10}{'cpu ms':>10}")
    for name, impl, wall, cpu in rows:
        print(f"{name:<16}{impl:<32}{wall * 1e3:>10.2f}{cpu * 1e3:>10.2f}")
    times = cpu_seconds
    iou_cpu_ratio = times["iou 1000x1000|shapely loop"] / times["iou 1000x1000|rotated_iou float32"]
    nms_cpu_ratio = times["onms 2000|shapely loop"] / times["onms 2000|onms float32"]
    print(
        f"iou: float32 {iou_base / iou32:.0f}x (CPU time {iou_cpu_ratio:.0f}x), float64 "
        f"{iou_base / iou64:.0f}x faster than shapely; max |diff| float64 vs shapely {iou_error:.1e}"
    )
    print(
        f"onms: {nms_base / nms32:.0f}x (CPU time {nms_cpu_ratio:.0f}x) faster than the shapely loop, "
        f"{nms_base_filtered / nms32:.0f}x than with the circle filter; kept {kept.numel()} of "
        f"{candidates.shape[0]}, same as shapely: {agree}"
    )
    if args.json:
        print(
            json.dumps(
                {
                    "runs": args.runs,
                    "threads": torch.get_num_threads(),
                    "iou_1000x1000_float32_ms": iou32 * 1e3,
                    "iou_1000x1000_float64_ms": iou64 * 1e3,
                    "iou_1000x1000_shapely_ms": iou_base * 1e3,
                    "iou_1000x1000_torch_kernel_ms": iou_torch * 1e3,
                    "iou_speedup_float32_cpu": iou_cpu_ratio,
                    "iou_speedup_float32": iou_base / iou32,
                    "iou_max_abs_diff_float64": iou_error,
                    "onms_2000_ms": nms32 * 1e3,
                    "onms_2000_shapely_ms": nms_base * 1e3,
                    "onms_2000_torch_kernel_ms": nms_torch * 1e3,
                    "onms_speedup_cpu": nms_cpu_ratio,
                    "onms_2000_shapely_circle_filter_ms": nms_base_filtered * 1e3,
                    "onms_speedup": nms_base / nms32,
                    "onms_speedup_vs_filtered": nms_base_filtered / nms32,
                    "onms_kept": kept.numel(),
                    "onms_agrees_with_shapely": agree,
                    "cpu_ms": {key: value * 1e3 for key, value in cpu_seconds.items()},
                    "load_average": load,
                }
            )
        )
    return 0
