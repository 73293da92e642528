"""``occupancy bench api``: the pipeline's rates with many HTTP/WebSocket clients, and ``/count`` latency.

Runs the daemon's hub and API in this process, with ``--video-clients`` WebSocket video clients and
``--pollers`` clients polling ``GET /count`` at 10 Hz on loopback, and compares the frame and
detection rates against a run with no clients in the same process. The hub is fed by
:class:`bench.synthetic_feed.SyntheticFeed` (frames drawn, H.264 by PyAV libx264 like the pipeline's encoder, counts at a
fixed rate): it measures what the API costs the process, not the detector.
"""

from __future__ import annotations

import argparse
import asyncio
import fractions
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.options import add_json, add_runs
from bench.synthetic_feed import SyntheticFeed, synthetic_hub
from service.hub import Hub


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--video-clients", type=int, default=20, help="concurrent video WebSocket clients")
    parser.add_argument("--pollers", type=int, default=50, help="clients polling GET /count at --poll-hz")
    parser.add_argument("--poll-hz", type=float, default=10.0, help="requests per second per poller")
    parser.add_argument("--seconds", type=float, default=8.0, help="length of each measured phase")
    add_runs(parser, 3, "baseline/loaded phase pairs (medians reported)")
    parser.add_argument(
        "--synthetic",
        action="store_true",
        help="feed the hub from an encoder thread instead of running the real daemon",
    )
    parser.add_argument("--weights", default=None, help="detector weights for the daemon (default: shipped)")
    add_json(parser)


class _Target:
    """What the load runs against: the real daemon on a rendered clip, or a synthetic hub + API."""

    def __init__(self, args: argparse.Namespace, tmp: Path) -> None:
        self.kind = "synthetic"
        self._daemon: Any = None
        self._server: Any = None
        self._feed: SyntheticFeed | None = None
        if not args.synthetic:
            try:
                self._start_daemon(args, tmp)
                self.kind = "daemon"
            except ImportError as err:
                print(
                    f"bench api: real daemon unavailable ({err}); using the synthetic feed", file=sys.stderr
                )
        if self.kind == "synthetic":
            self._start_synthetic()

    def _start_daemon(self, args: argparse.Namespace, tmp: Path) -> None:
        from service.app import Daemon
        from service.config.model import DaemonConfig

        clip = _render_clip(tmp / "clip.mp4")
        config = DaemonConfig.model_validate(
            {"cameras": [{"id": "cam0", "source": str(clip), "loop": True}], "data_dir": str(tmp / "data")}
        )
        config.http.port = 0
        config.http.max_video_clients = max(32, args.video_clients + 1)
        config.zenoh.enabled = False
        weights = Path(args.weights) if args.weights else _shipped_weights()
        if weights is None:
            weights = _random_weights(tmp / "tiny.pt")
            self.weights_note = "random sarm-tiny (input 128): shipped weights not found"
        else:
            self.weights_note = str(weights)
        config.model.weights = weights
        self._daemon = Daemon(config).start()
        self.hub: Hub = self._daemon.hub
        self.port: int = int(self._daemon.http_port)
        self.ctx = self._daemon.api_server.app.state.api

    def _start_synthetic(self) -> None:
        from service.api import create_app
        from service.api.server import ApiServer
        from service.config.model import HttpConfig

        hub, feeds = synthetic_hub(
            1, width=640, height=640, fps=15.0, gop=30, detect_every=3, bitrate_kbps=1500
        )
        config = HttpConfig.model_validate({"host": "127.0.0.1", "port": 0, "max_video_clients": 1000})
        self._server = ApiServer(create_app(hub, None, config), config)
        self._server.start()
        self._feed = feeds[0].start()
        self.hub, self.port, self.ctx = hub, self._server.port, self._server.app.state.api
        self.weights_note = "none (synthetic feed: 640x640 @ 15 fps, a count every 3rd frame)"

    def rates(self, seconds: float) -> tuple[float, float, float]:
        """Source frames/s, detection passes/s and this process's CPU (cores) over ``seconds``."""
        counters = self.hub.cameras()[0].counters
        f0, d0, t0, c0 = counters.frames_in, counters.detections_run, time.perf_counter(), time.process_time()
        time.sleep(seconds)
        span = time.perf_counter() - t0
        cpu = (time.process_time() - c0) / span
        return (counters.frames_in - f0) / span, (counters.detections_run - d0) / span, cpu

    def close(self) -> None:
        if self._daemon is not None:
            self._daemon.stop()
        if self._server is not None:
            self._server.stop(2.0)
        if self._feed is not None:
            self._feed.stop()


def _shipped_weights() -> Path | None:
    from models.detector import DEFAULT_WEIGHTS

    return DEFAULT_WEIGHTS if DEFAULT_WEIGHTS.is_file() else None


def _random_weights(path: Path) -> Path:
    import torch

    from models.net import build_model
    from models.weights import WeightsMeta, save_weights

    torch.manual_seed(0)
    model = build_model("sarm-tiny", input_size=128)
    save_weights(path, model, WeightsMeta.for_model(model, conf_threshold=0.3))
    return path


def _render_clip(path: Path, frames: int = 90, size: int = 640, fps: int = 15) -> Path:
    """A looping overhead-like clip: a grey disc with moving blobs, H.264."""
    import av
    import cv2

    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=fractions.Fraction(fps))
        stream.width = stream.height = size
        stream.pix_fmt = "yuv420p"
        stream.options = {"preset": "ultrafast", "g": "30", "bf": "0"}
        for i in range(frames):
            img = np.zeros((size, size, 3), np.uint8)
            cv2.circle(img, (size // 2, size // 2), size // 2 - 2, (90, 90, 90), -1)
            for k in range(3):
                x = int(size * (0.2 + 0.6 * ((i * (k + 1) * 3) % frames) / frames))
                cv2.ellipse(
                    img,
                    (x, int(size * (0.3 + 0.2 * k))),
                    (size // 20, size // 9),
                    30 * k,
                    0,
                    360,
                    (40, 60, 200),
                    -1,
                )
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)
    return path


# -- load generators: separate processes, so that client CPU is not charged to the daemon's process


async def _poll(
    port: int, path: str, hz: float, stop_at: float, latencies: list[float], errors: list[int]
) -> None:
    """One keep-alive HTTP/1.1 client issuing ``GET path`` at ``hz``; latency per request in seconds."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    request = f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode()
    period = 1.0 / hz
    next_at = time.perf_counter() + period * (hash(path) % 100) / 100
    loop = asyncio.get_running_loop()
    try:
        while loop.time() < stop_at:
            await asyncio.sleep(max(0.0, next_at - time.perf_counter()))
            next_at += period
            t0 = time.perf_counter()
            writer.write(request)
            head = await reader.readuntil(b"\r\n\r\n")
            length = 0
            for line in head.split(b"\r\n"):
                if line.lower().startswith(b"content-length:"):
                    length = int(line.split(b":")[1])
            await reader.readexactly(length)
            latencies.append(time.perf_counter() - t0)
            if not head.startswith(b"HTTP/1.1 200"):
                errors.append(1)
    finally:
        writer.close()


def _pollers_main(port: int, n: int, hz: float, seconds: float, out: Any) -> None:
    async def main() -> dict[str, Any]:
        latencies: list[float] = []
        errors: list[int] = []
        stop_at = asyncio.get_running_loop().time() + seconds
        await asyncio.gather(
            *(_poll(port, "/api/v1/cameras/cam0/count", hz, stop_at, latencies, errors) for _ in range(n))
        )
        return {"latencies": latencies, "errors": len(errors)}

    out.send(asyncio.run(main()))


def _video_main(port: int, n: int, seconds: float, out: Any) -> None:
    import os

    from websockets.asyncio.client import connect

    # Real viewers are other machines: at a lower priority, the readers take less of the daemon's CPU
    # on a small host (they still read everything, or the server would skip them to keyframes).
    os.nice(10)

    async def client(stop_at: float, stats: list[tuple[int, int]]) -> None:
        frags = nbytes = 0
        async with connect(
            f"ws://127.0.0.1:{port}/api/v1/cameras/cam0/video", max_size=None, compression=None
        ) as ws:
            loop = asyncio.get_running_loop()
            while loop.time() < stop_at:
                try:
                    message = await asyncio.wait_for(ws.recv(), max(0.01, stop_at - loop.time()))
                except TimeoutError:
                    break
                if isinstance(message, bytes):
                    frags += 1
                    nbytes += len(message)
        stats.append((frags, nbytes))

    async def main() -> dict[str, Any]:
        stats: list[tuple[int, int]] = []
        stop_at = asyncio.get_running_loop().time() + seconds
        await asyncio.gather(*(client(stop_at, stats) for _ in range(n)))
        return {"fragments": [s[0] for s in stats], "bytes": sum(s[1] for s in stats)}

    out.send(asyncio.run(main()))


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def run(args: argparse.Namespace) -> int:
    import multiprocessing as mp
    import tempfile

    from service.errors import UsageError

    if args.video_clients < 0 or args.pollers < 0 or args.seconds <= 0 or args.runs < 1 or args.poll_hz <= 0:
        raise UsageError("bench api: --video-clients/--pollers >= 0, --seconds/--poll-hz > 0, --runs >= 1")
    spawn = mp.get_context("spawn")
    with tempfile.TemporaryDirectory(prefix="bench-api-") as tmp:
        target = _Target(args, Path(tmp))
        try:
            time.sleep(3.0)  # warm-up: detector, encoder, first keyframes
            base: list[tuple[float, float, float]] = []
            loaded: list[tuple[float, float, float]] = []
            latencies: list[float] = []
            errors = 0
            fragments: list[int] = []
            nbytes = 0
            skips0 = sum(target.ctx.clients.skips.values())
            for _ in range(args.runs):
                base.append(target.rates(args.seconds))
                pipes, procs = [], []
                span = args.seconds + 2.0  # clients connect and settle first
                jobs: list[tuple[Any, tuple[Any, ...]]] = []
                if args.video_clients:
                    jobs.append((_video_main, (target.port, args.video_clients, span)))
                if args.pollers:
                    jobs.append((_pollers_main, (target.port, args.pollers, args.poll_hz, span)))
                for fn, fn_args in jobs:
                    recv, send = spawn.Pipe(duplex=False)
                    proc = spawn.Process(target=fn, args=(*fn_args, send), daemon=True)
                    proc.start()
                    pipes.append(recv)
                    procs.append(proc)
                time.sleep(1.5)
                loaded.append(target.rates(args.seconds))
                for recv, proc in zip(pipes, procs, strict=True):
                    result = recv.recv() if recv.poll(span + 30) else {}
                    proc.join(10)
                    latencies += result.get("latencies", [])
                    errors += result.get("errors", 0)
                    fragments += result.get("fragments", [])
                    nbytes += result.get("bytes", 0)
            skips = sum(target.ctx.clients.skips.values()) - skips0
        finally:
            target.close()
    fps0 = statistics.median(b[0] for b in base)
    hz0 = statistics.median(b[1] for b in base)
    fps1 = statistics.median(b[0] for b in loaded)
    hz1 = statistics.median(b[1] for b in loaded)
    cpu0 = statistics.median(b[2] for b in base)
    cpu1 = statistics.median(b[2] for b in loaded)
    span = args.seconds + 2.0
    result = {
        "target": target.kind,
        "weights": target.weights_note,
        "video_clients": args.video_clients,
        "pollers": args.pollers,
        "poll_hz": args.poll_hz,
        "seconds": args.seconds,
        "runs": args.runs,
        "fps_no_clients": round(fps0, 2),
        "fps_with_clients": round(fps1, 2),
        "fps_ratio": round(fps1 / fps0, 3) if fps0 else None,
        "detect_hz_no_clients": round(hz0, 2),
        "detect_hz_with_clients": round(hz1, 2),
        "detect_hz_ratio": round(hz1 / hz0, 3) if hz0 else None,
        "process_cpu_cores_no_clients": round(cpu0, 3),
        "process_cpu_cores_with_clients": round(cpu1, 3),
        "count_requests": len(latencies),
        "count_errors": errors,
        "count_p50_ms": round(_percentile(latencies, 0.50) * 1000, 2),
        "count_p95_ms": round(_percentile(latencies, 0.95) * 1000, 2),
        "count_p99_ms": round(_percentile(latencies, 0.99) * 1000, 2),
        "video_fragments_per_client_per_s": round(statistics.median(fragments) / span, 2)
        if fragments
        else 0.0,
        "video_mbit_per_s_total": round(nbytes * 8 / (span * args.runs) / 1e6, 2),
        "video_keyframe_skips": skips,
    }
    if args.json:
        print(json.dumps(result))
    else:
        width = max(len(k) for k in result)
        for key, value in result.items():
            print(f"{key:<{width}}  {value}")
    return 0
