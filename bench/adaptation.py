"""``occupancy bench adaptation --source FOLDER``: a daemon adapting one camera in the background.

Runs the real daemon (shipped default weights unless ``--weights``) on one camera, ``--source`` (an
image folder, glob or video, played looped at ``--fps``), with ``adaptation.enabled`` and the given
``--frames``, ``--minutes``, ``--threads``; waits until the camera runs its adapted weights (or the
adaptation is rejected or fails) and prints: seconds collecting, seconds adapting, the agreement
with the teacher before and after, and the camera's detection passes per second while collecting,
while the adaptation process runs (at niceness 19 beside the daemon) and after the switch.
The adapted weights stay in ``--data-dir`` (``adaptation/{camera}/site.pt``) for measuring, e.g.
``python -m models.teacher.measure --detector sarm --weights DIR/adaptation/cam/site.pt``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

from bench.options import add_json

SAMPLE_S = 2.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", required=True, help="the camera: image folder, glob or video (looped)")
    parser.add_argument("--data-dir", type=Path, required=True, help="the daemon's data folder (kept)")
    parser.add_argument("--weights", type=Path, help="starting weights (default: the shipped ones)")
    parser.add_argument("--frames", type=int, default=48, help="frames to collect (48)")
    parser.add_argument("--interval", type=float, default=0.0, help="seconds between collected frames (0)")
    parser.add_argument("--minutes", type=float, default=8.0, help="fine-tuning budget (8)")
    parser.add_argument("--threads", type=int, default=2, help="threads of the adaptation process (2)")
    parser.add_argument(
        "--fps", type=float, default=15.0, help="frames taken from the source per second (15)"
    )
    parser.add_argument("--timeout", type=float, default=7200.0, help="give up after this many seconds")
    add_json(parser)


def run(args: argparse.Namespace) -> int:
    from service.app import Daemon
    from service.config.model import AdaptationConfig, CameraConfig, DaemonConfig
    from service.types import AdaptationState

    adaptation = AdaptationConfig(
        enabled=True, frames=args.frames, interval_s=args.interval, minutes=args.minutes, threads=args.threads
    )
    camera = CameraConfig(id="cam", source=args.source, loop=True, fps=args.fps, adaptation=adaptation)
    config = DaemonConfig(cameras=[camera], data_dir=args.data_dir)
    config.model.weights = args.weights
    config.zenoh.enabled = False
    config.http.enabled = False
    rates: dict[str, list[float]] = {"collecting": [], "adapting": [], "adapted": []}
    times: dict[str, float] = {}
    start = time.monotonic()
    with Daemon(config) as daemon:
        cam = daemon.hub.get("cam")
        assert cam is not None
        while time.monotonic() - start < args.timeout:
            status = cam.adaptation
            assert status is not None
            state = str(status.state)
            times.setdefault(state, time.monotonic() - start)
            if status.state not in (AdaptationState.COLLECTING, AdaptationState.ADAPTING):
                break
            time.sleep(SAMPLE_S)
            rates[state].append(cam.detect_hz)
        settled = time.monotonic()
        while time.monotonic() - settled < 5 * SAMPLE_S:
            time.sleep(SAMPLE_S)
            rates["adapted"].append(cam.detect_hz)
    assert status is not None
    finished = next((times[s] for s in ("adapted", "rejected", "failed") if s in times), None)
    adapting_at = times.get("adapting")
    result: dict[str, Any] = {
        "state": str(status.state),
        "collect_s": round(adapting_at, 1) if adapting_at is not None else None,
        "adapt_s": round(finished - adapting_at, 1)
        if finished is not None and adapting_at is not None
        else None,
        "before": status.before,
        "after": status.after,
        "error": status.error,
        "weights": status.weights,
        "detect_hz": {k: round(statistics.median(v), 2) if v else None for k, v in rates.items()},
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"state {result['state']}: collecting {result['collect_s']} s, adapting {result['adapt_s']} s")
    if status.before and status.after:
        b, a = status.before, status.after
        print(
            f"agreement with the teacher on held-back frames: AP50 {b['ap50']:.3f} -> {a['ap50']:.3f}, "
            f"count error {b['count_mae']:.2f} -> {a['count_mae']:.2f} (threshold {b['conf']:.3f} -> {a['conf']:.3f})"
        )
    hz = result["detect_hz"]
    print(
        f"detection passes/s (median): collecting {hz['collecting']}, adapting {hz['adapting']}, after {hz['adapted']}"
    )
    if status.error:
        print(f"error: {status.error}")
    return 0 if status.state != AdaptationState.FAILED else 1
