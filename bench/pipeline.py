"""``occupancy bench pipeline``: the daemon's per-camera rates and arrival-to-count latency.

One (or ``--cameras N``) 2048x2048 15 fps H.264 sources (a clip made here, played like a camera at
its native rate, looped) through the real pipeline: decode, detection with the default model,
counting, annotation, libx264 encoding, history. Prints the output stream rate, the detection rate,
the latency from a frame's arrival (decoded) to its count being published (p50/p95), process CPU and
resident memory over time, and, as the baseline measured in the same process, the detector alone on
the same frames (passes per second, median of 3 runs).

Change gating (``model.max_carry_s``): ``detect_hz_per_camera`` and the latencies count detection
passes only; ``carried_hz_per_camera`` the counts carried because the picture had not changed.
``--still`` plays a clip whose picture stands still (the same frame throughout) and runs the daemon
twice in the same process, gated as configured and with gating off (``max_carry_s: 0``): ``ungated``
holds the second run's rates and ``passes_saved`` the share of passes gating saved.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
import time
from fractions import Fraction
from pathlib import Path
from typing import Any

from bench.options import add_json

SIZE = 2048
FPS = 15


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cameras", type=int, default=1, help="number of 2048x2048 15 fps sources (default 1)"
    )
    parser.add_argument(
        "--seconds", type=float, default=30.0, help="measured time after warm-up (default 30)"
    )
    parser.add_argument("--weights", help="weights file (default: the bundled ones, else an untrained model)")
    parser.add_argument(
        "--threads", type=int, help="torch intra-op threads (default: the daemon's, cores - 1)"
    )
    parser.add_argument("--frame-nice", type=int, default=5, help="frame_path_nice (default 5; 0: off)")
    parser.add_argument("--detect-hz", type=float, help="cap detection passes per second per camera")
    parser.add_argument("--sample-s", type=float, default=10.0, help="CPU/RSS sampling period (default 10 s)")
    parser.add_argument(
        "--max-carry-s", type=float, help="model.max_carry_s of the run (default: the daemon's; 0: no gating)"
    )
    parser.add_argument(
        "--still",
        action="store_true",
        help="a scene standing still (one frame throughout); runs again with gating off, same process",
    )
    add_json(parser)


def make_source(path: Path, seconds: float = 4.0, *, still: bool = False) -> Path:
    """A 2048x2048 15 fps H.264 MP4 of moving blobs in a fisheye-like disc (``still``: blobs that
    do not move, the same picture in every frame)."""
    import av
    import cv2
    import numpy as np

    frames = int(seconds * FPS)
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=Fraction(FPS))
        stream.width = stream.height = SIZE
        stream.pix_fmt = "yuv420p"
        stream.options = {"preset": "ultrafast", "g": str(FPS), "bf": "0", "crf": "28"}
        for i in range(frames):
            t = 0 if still else i
            image = np.zeros((SIZE, SIZE, 3), np.uint8)
            cv2.circle(image, (SIZE // 2, SIZE // 2), SIZE // 2 - 8, (70, 80, 90), -1)
            for k in range(6):
                angle = 2 * np.pi * (k / 6 + t / frames)
                x = int(SIZE / 2 + 0.3 * SIZE * np.cos(angle))
                y = int(SIZE / 2 + 0.3 * SIZE * np.sin(angle))
                cv2.ellipse(
                    image, (x, y), (60, 140), np.degrees(angle) + 90, 0, 360, (40 + 30 * k, 90, 200), -1
                )
            frame = av.VideoFrame.from_ndarray(image, format="bgr24")
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)
    return path


def load_model(weights: str | None) -> tuple[Any, str]:
    """The detector and a note on which it is."""
    import models
    from models.detector import DEFAULT_WEIGHTS, Detector
    from models.net import build_model

    if weights:
        return models.load_detector(weights), f"weights {weights}"
    if DEFAULT_WEIGHTS.is_file():
        return models.load_detector(), f"bundled weights {DEFAULT_WEIGHTS.name}"
    model = build_model("sarm-mobilenetv2")
    note = "UNTRAINED sarm-mobilenetv2 (no bundled weights yet): rates are real, counts are not"
    return Detector.from_model(model, conf_threshold=0.3, nms_threshold=0.45), note


def percentile(values: list[float], q: float) -> float:
    import numpy as np

    return float(np.percentile(values, q)) if values else float("nan")


def proc_sample() -> tuple[float, int]:
    """(CPU seconds used by this process so far, resident kB)."""
    t = os.times()
    rss = next(
        int(line.split()[1])
        for line in Path("/proc/self/status").read_text().splitlines()
        if line.startswith("VmRSS")
    )
    return t.user + t.system, rss


def stage_costs(detector: Any, source: Path, cameras: int) -> dict[str, float]:
    """CPU and wall milliseconds of each per-frame stage, run one after another in this thread.

    CPU time (``time.process_time``, every thread of the process) is what a stage costs whatever
    else the machine is doing; wall time depends on the load. ``detect_*`` is one pass over a
    batch of ``cameras`` frames; ``detector_alone_passes_hz`` (the baseline) is the median of 3 runs.
    """
    import statistics

    import av
    import numpy as np
    import torch

    from service.config.model import VideoConfig
    from service.pipeline.annotate import compose, draw, fit
    from service.pipeline.encode import H264Encoder, output_size
    from service.sources.streams import work_dims

    video = VideoConfig()
    work_side = max(video.max_side, int(getattr(detector, "input_size", 608)))
    n = 30
    images = []
    with av.open(str(source)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        cpu, wall = time.process_time(), time.perf_counter()
        for frame in container.decode(stream):
            w, h = work_dims(frame.width, frame.height, work_side)
            images.append(frame.to_ndarray(format="bgr24", width=w, height=h))
            if len(images) == n:
                break
        decode = ((time.process_time() - cpu) / n, (time.perf_counter() - wall) / n)
    original = (SIZE, SIZE)
    out_w, out_h = output_size(SIZE, SIZE, video.max_side)
    encoder = H264Encoder("bench", out_w, out_h, FPS, video)
    placement = fit(original, (out_w, out_h))
    boxes = np.array([[400 + 120 * k, 900, 80, 200, 15 * k] for k in range(10)], np.float32)
    counted = np.ones(10, bool)
    cpu, wall = time.process_time(), time.perf_counter()
    for i, image in enumerate(images):
        out = compose(image, placement, original)
        draw(out, placement, boxes, counted, 10, "bench", None)
        encoder.encode(out, i * 6000)
    output = ((time.process_time() - cpu) / n, (time.perf_counter() - wall) / n)
    encoder.close()
    batch = images[:cameras] if cameras <= len(images) else [images[0]] * cameras
    detector.detect_batch(batch)  # warm-up
    cpu = time.process_time()
    rates = []
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(2):
            detector.detect_batch(batch)
        rates.append(2 / (time.perf_counter() - start))
    detect_cpu = (time.process_time() - cpu) / 6
    detect_wall = 1 / statistics.median(rates)
    return {
        "decode_convert_cpu_ms": round(1000 * decode[0], 1),
        "decode_convert_wall_ms": round(1000 * decode[1], 1),
        "annotate_encode_cpu_ms": round(1000 * output[0], 1),
        "annotate_encode_wall_ms": round(1000 * output[1], 1),
        "detect_pass_cpu_ms": round(1000 * detect_cpu, 1),
        "detect_pass_wall_ms": round(1000 * detect_wall, 1),
        "detector_alone_passes_hz": round(statistics.median(rates), 2),
        # CPU cores the frame path needs at 15 fps per camera, and what is left for detection on 2
        "frame_path_cores": round(cameras * FPS * (decode[0] + output[0]), 2),
        # the detection rate an idle 2-core box could give with what the frame path leaves (the
        # detector runs on at most torch.get_num_threads() cores)
        "detect_hz_ceiling_2_cores": round(
            min(float(torch.get_num_threads()), max(0.0, 2 - cameras * FPS * (decode[0] + output[0])))
            / detect_cpu,
            2,
        ),
    }


def run_daemon(
    args: argparse.Namespace, detector: Any, source: Path, data_dir: Path, max_carry_s: float | None
) -> dict[str, Any]:
    """The daemon on ``args.cameras`` copies of ``source`` for ``args.seconds`` after a 5 s warm-up:
    rates, latencies, CPU and memory (``max_carry_s`` None: the daemon's default gating)."""
    from service.app import Daemon
    from service.config.model import CameraConfig, DaemonConfig
    from service.types import CountSnapshot, VideoSample

    config = DaemonConfig(
        cameras=[CameraConfig(id=f"cam{i}", source=str(source), loop=True) for i in range(args.cameras)],
        data_dir=data_dir,
    )
    config.zenoh.enabled = False
    config.http.enabled = False
    config.model.detector = "sarm"  # the cameras count with SARM, as proven cameras do (issue 29)
    config.model.detect_hz = args.detect_hz
    if max_carry_s is not None:
        config.model.max_carry_s = max_carry_s
    config.frame_path_nice = args.frame_nice
    lock = threading.Lock()
    measuring = threading.Event()
    latencies: list[float] = []
    counts = {f"cam{i}": 0 for i in range(args.cameras)}
    carried = {f"cam{i}": 0 for i in range(args.cameras)}
    people: list[int] = []
    samples = {f"cam{i}": 0 for i in range(args.cameras)}

    def on_count(snapshot: CountSnapshot) -> None:
        if measuring.is_set():
            with lock:
                people.append(snapshot.count)
                if snapshot.carried:
                    carried[snapshot.camera] += 1
                else:
                    latencies.append(snapshot.latency_s)
                    counts[snapshot.camera] += 1

    def on_sample(sample: VideoSample) -> None:
        if measuring.is_set():
            samples[sample.camera] += 1

    daemon = Daemon(config, detector=detector)
    for cam in daemon.hub.cameras():
        cam.counts.subscribe(on_count)
        cam.video.subscribe(on_sample)
    timeline: list[dict[str, float]] = []
    with daemon:
        time.sleep(5.0)  # warm-up: first keyframes, torch's first passes
        cpu0, rss0 = proc_sample()
        start = time.monotonic()
        frames_in0 = sum(c.counters.frames_in for c in daemon.hub.cameras())
        measuring.set()
        next_sample = start + args.sample_s
        last_cpu, last_t = cpu0, start
        while (now := time.monotonic()) < start + args.seconds:
            time.sleep(min(0.5, max(0.0, min(next_sample, start + args.seconds) - now)))
            now = time.monotonic()
            if now >= next_sample or now >= start + args.seconds:
                cpu, rss = proc_sample()
                timeline.append(
                    {
                        "t_s": round(now - start, 1),
                        "cpu_pct": round(100 * (cpu - last_cpu) / (now - last_t), 1),
                        "rss_mb": round(rss / 1024, 1),
                    }
                )
                last_cpu, last_t = cpu, now
                next_sample = now + args.sample_s
        measuring.clear()
        elapsed = time.monotonic() - start
        cpu1, rss1 = proc_sample()
        frames_in = sum(c.counters.frames_in for c in daemon.hub.cameras()) - frames_in0
        dropped = sum(c.counters.frames_dropped for c in daemon.hub.cameras())
        batches = list(daemon.pipeline.detect.batch_sizes) if daemon.pipeline else []
    deadline = time.monotonic() + 60
    while daemon.lingering_threads() and time.monotonic() < deadline:  # let a long pass finish
        time.sleep(0.1)
    return {
        "seconds": round(elapsed, 1),
        "max_carry_s": config.model.max_carry_s,
        "input_fps_per_camera": round(frames_in / elapsed / args.cameras, 2),
        "output_fps_per_camera": round(sum(samples.values()) / elapsed / args.cameras, 2),
        "detect_hz_per_camera": round(sum(counts.values()) / elapsed / args.cameras, 2),
        "detect_hz_total": round(sum(counts.values()) / elapsed, 2),
        "carried_hz_per_camera": round(sum(carried.values()) / elapsed / args.cameras, 2),
        "mean_count": round(sum(people) / len(people), 3) if people else float("nan"),
        "mean_batch": round(sum(batches) / len(batches), 2) if batches else 0.0,
        "latency_p50_ms": round(1000 * percentile(latencies, 50), 1),
        "latency_p95_ms": round(1000 * percentile(latencies, 95), 1),
        "cpu_pct": round(100 * (cpu1 - cpu0) / elapsed, 1),
        "rss_start_mb": round(rss0 / 1024, 1),
        "rss_end_mb": round(rss1 / 1024, 1),
        "frames_dropped": dropped,
        "timeline": timeline,
    }


def run(args: argparse.Namespace) -> int:
    from service.errors import UsageError

    if args.cameras < 1 or args.seconds <= 0:
        raise UsageError("--cameras must be >= 1 and --seconds > 0")
    if args.max_carry_s is not None and not 0 <= args.max_carry_s <= 60:
        raise UsageError("--max-carry-s must be within 0..60")
    import torch

    from service.app import default_torch_threads

    threads = args.threads or default_torch_threads()
    torch.set_num_threads(threads)
    detector, note = load_model(args.weights)
    with tempfile.TemporaryDirectory(prefix="occupancy-bench-") as tmp:
        source = make_source(Path(tmp) / "source.mp4", still=args.still)
        costs = stage_costs(detector, source, args.cameras)
        baseline_hz = costs["detector_alone_passes_hz"]
        row = run_daemon(args, detector, source, Path(tmp) / "data", args.max_carry_s)
        ungated = run_daemon(args, detector, source, Path(tmp) / "data-ungated", 0.0) if args.still else None
    elapsed = row["seconds"]
    total_hz = row["detect_hz_total"]
    result: dict[str, Any] = {
        "model": note,
        "cameras": args.cameras,
        "source": f"{SIZE}x{SIZE} H.264 at {FPS} fps (file, paced, looped)"
        + (", one picture standing still" if args.still else ""),
        "still": args.still,
        **{k: v for k, v in row.items() if k not in ("timeline", "cpu_pct", "rss_start_mb", "rss_end_mb")},
        **costs,
        "detector_alone_frames_hz": round(baseline_hz * args.cameras, 2),
        "pipeline_vs_detector_alone": round(total_hz / (baseline_hz * args.cameras), 2),
        "cpu_pct": row["cpu_pct"],
        "rss_start_mb": row["rss_start_mb"],
        "rss_end_mb": row["rss_end_mb"],
        "timeline": row["timeline"],
        "cores": os.cpu_count(),
        "torch_threads": threads,
        "frame_path_nice": args.frame_nice,
        "load_average_1m": round(os.getloadavg()[0], 2),
    }
    result["seconds"] = elapsed
    if ungated is not None:
        result["ungated"] = {k: v for k, v in ungated.items() if k != "timeline"}
        base = ungated["detect_hz_total"]
        result["passes_saved"] = round(1 - total_hz / base, 3) if base else float("nan")
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"model: {note}")
    for key, value in result.items():
        if key not in ("model", "timeline", "ungated"):
            print(f"  {key:28s} {value}")
    if ungated is not None:
        print("  gating off (max_carry_s 0), same process:")
        for key, value in result["ungated"].items():
            print(f"    {key:26s} {value}")
    print("  time_s  cpu_%   rss_MB")
    for row_ in result["timeline"]:
        print(f"  {row_['t_s']:6.1f}  {row_['cpu_pct']:5.1f}  {row_['rss_mb']:7.1f}")
    return 0
