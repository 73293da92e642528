"""Where the teacher's time goes, and what its settings cost: ``python -m bench.teacher_profile``.

Two parts, both on one frame (the 2048x2048 ``Lunch2_000001.jpg`` of ``../shared/data/real`` by
default, ``--image`` another), in one process so that every figure sees the same machine load:

* **stages** of the default teacher's ``detect()``, each timed alone (median of ``--runs``): the
  low-light probe (and brightening, with ``--dark``), cutting the windows (one ``cv2.warpAffine``
  each, as the teacher does, and one ``cv2.remap`` of the whole batch from maps made once, with float
  and with fixed-point maps, and how far each is from the warp in grey levels), the network, the
  decoding, mapping the boxes back and ONMS with box merging;
* **variants**: the whole ``detect()`` of the teacher with each ``--variant`` (``TeacherConfig``
  fields as JSON), interleaved run by run with the default teacher and the Darknet-53 reference
  forward at 608 of ``occupancy bench detector`` (``bench.detector``); medians after two
  warm-ups, as ratios to both (absolute times on a shared machine are noise; ratios in one process
  much less so).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from models.box_merge import suppress
from models.teacher.lowlight import brighten_dim
from models.teacher.measure import DEFAULT_REAL, darken
from models.teacher.teacher import MAX_CANDIDATES, FisheyeTeacher, TeacherConfig
from models.teacher.windows import Window, cut_windows, window_boxes_to_frame

FRAME = DEFAULT_REAL / "Lunch2_000001.jpg"


def median_ms(fn: Callable[[], Any], runs: int) -> tuple[float, Any]:
    """``fn``'s median wall time over ``runs`` calls in milliseconds, and its last result."""
    times, result = [], None
    for _ in range(runs):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times), result


def _bind(fn: Callable[..., Any], *args: Any) -> Callable[[], Any]:
    """``fn`` with its arguments bound now (a lambda in a loop would see the last ones)."""
    return lambda: fn(*args)


def remap_maps(windows: list[Window], size: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Float ``cv2.remap`` maps ``x, y`` (``[N * size, width]`` float32 frame pixels) that cut all
    ``N`` windows as one ``[N * size, width]`` image: window ``i`` is rows ``i * size`` on."""
    ys, xs = np.mgrid[0:size, 0:width].astype(np.float64)
    map_x = np.empty((len(windows) * size, width), np.float32)
    map_y = np.empty_like(map_x)
    for i, window in enumerate(windows):
        m = window.matrix
        rows = slice(i * size, (i + 1) * size)
        map_x[rows] = m[0, 0] * xs + m[0, 1] * ys + m[0, 2]
        map_y[rows] = m[1, 0] * xs + m[1, 1] * ys + m[1, 2]
    return map_x, map_y


def remap_cut(frame: np.ndarray, maps: tuple[np.ndarray, np.ndarray | None], count: int) -> np.ndarray:
    """``[count, size, width, 3]`` uint8 windows cut from the ``[H, W, 3]`` frame with one remap."""
    out = cv2.remap(frame, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return out.reshape(count, -1, out.shape[1], 3)


def stages(teacher: FisheyeTeacher, frame: np.ndarray, runs: int) -> dict[str, float]:
    """Milliseconds of each stage of ``teacher.detect(frame)`` (see the module doc), and the cut
    differences ``*_max_diff`` (grey levels) of the remap cuts from the warp cut."""
    out: dict[str, float] = {}
    out["low_light"], lit = median_ms(lambda: brighten_dim(frame), runs)
    disc, windows = teacher._plan(lit.shape[1], lit.shape[0])
    size, width = teacher.config.input_shape
    out["cut_warp"], crops = median_ms(lambda: cut_windows(lit, windows, size, width), runs)
    float_maps = remap_maps(windows, size, width)
    fixed_maps = cv2.convertMaps(*float_maps, cv2.CV_16SC2)
    for name, maps in (("cut_remap_float", float_maps), ("cut_remap_fixed", fixed_maps)):
        out[name], cut = median_ms(_bind(remap_cut, lit, maps, len(windows)), runs)
        out[f"{name}_max_diff"] = float(np.abs(cut.astype(np.int16) - crops).max())
    step = teacher.upright.batch or len(windows)
    out["network"], heads = median_ms(
        lambda: [teacher.upright.raw(crops[i : i + step]) for i in range(0, len(crops), step)], runs
    )
    per_window = [[h[i] for h in batch] for batch in heads for i in range(batch[0].shape[0])]
    out["decode"], found = median_ms(lambda: [teacher.upright._decode(h) for h in per_window], runs)

    def map_back() -> np.ndarray:
        rows = []
        for window, result in zip(windows, found, strict=True):
            keep = teacher._keep(window, result.boxes)
            boxes = window_boxes_to_frame(result.boxes[keep], window, disc)
            rows.append(np.concatenate([boxes, result.scores[keep, None]], axis=1))
        return np.concatenate(rows)

    out["map_back"], rows = median_ms(map_back, runs)
    candidates = torch.from_numpy(rows)
    cfg = teacher.config

    def onms() -> torch.Tensor:
        with torch.inference_mode():
            return suppress(
                candidates,
                min_score=cfg.conf_threshold,
                max_candidates=MAX_CANDIDATES,
                iou_threshold=cfg.nms_threshold,
                merge=cfg.box_merge,
            )

    out["onms"], _ = median_ms(onms, runs)
    out["detect"], _ = median_ms(lambda: teacher.detect(frame), runs)
    return out


def variants(
    configs: dict[str, TeacherConfig], frame: np.ndarray, runs: int, threads: int
) -> dict[str, dict[str, float]]:
    """Each teacher's ``detect(frame)`` and the reference forward at 608, interleaved run by run
    (two warm-ups): per name ``ms`` and ``x_reference``; the first config is ``x_first``'s base."""
    from bench.detector import _reference_network

    reference, x = _reference_network(), torch.rand(1, 3, 608, 608)
    teachers = {name: FisheyeTeacher(cfg, threads=threads) for name, cfg in configs.items()}
    calls: dict[str, Callable[[], Any]] = {"reference forward 608": lambda: reference(x)}
    calls |= {name: _bind(t.detect, frame) for name, t in teachers.items()}
    times: dict[str, list[float]] = {name: [] for name in calls}
    with torch.inference_mode():
        for run in range(runs + 2):
            for name, call in calls.items():
                start = time.perf_counter()
                call()
                if run >= 2:
                    times[name].append(time.perf_counter() - start)
    ms = {name: 1e3 * statistics.median(t) for name, t in times.items()}
    ref, first = ms["reference forward 608"], ms[next(iter(configs))]
    return {name: {"ms": v, "x_reference": v / ref, "x_first": v / first} for name, v in ms.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="the teacher's stages and the cost of its settings")
    parser.add_argument("--image", type=Path, default=FRAME, help="the frame (default: Lunch2, 2048x2048)")
    parser.add_argument("--runs", type=int, default=5, help="timed runs (median)")
    parser.add_argument("--threads", type=int, default=2, help="ONNX Runtime and torch threads")
    parser.add_argument("--dark", action="store_true", help="darken the frame first (measure.darken)")
    parser.add_argument(
        "--variant", type=json.loads, action="append", default=[], metavar="JSON", help="TeacherConfig fields"
    )
    parser.add_argument("--no-stages", action="store_true", help="only the variants")
    args = parser.parse_args(argv)
    frame = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
    if frame is None:
        raise SystemExit(f"{args.image}: cannot read the image (it needs ../shared/data/real, or --image)")
    if args.dark:
        frame = darken(frame)
    torch.set_num_threads(args.threads)
    print(
        f"{args.image.name} {frame.shape[1]}x{frame.shape[0]}, {args.threads} threads, median of {args.runs}"
    )
    if not args.no_stages:
        for name, value in stages(FisheyeTeacher(threads=args.threads), frame, args.runs).items():
            unit = "grey levels" if name.endswith("max_diff") else "ms"
            print(f"  {name:24s} {value:8.1f} {unit}")
    configs = {"default": TeacherConfig()} | {
        json.dumps(v): replace(TeacherConfig(), **v) for v in args.variant
    }
    for name, row in variants(configs, frame, args.runs, args.threads).items():
        print(
            f"  {name:56s} {row['ms']:8.1f} ms {row['x_reference']:6.3f}x reference {row['x_first']:6.3f}x default"
        )


if __name__ == "__main__":
    main()
