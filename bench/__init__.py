"""The lab: speed figures printed as a table, or JSON with ``--json`` (``occupancy bench TARGET``).

A checkout's folder beside the packages, not in the wheel: the daemon, the models and the clients
never import it (an import-linter contract), and ``service.cli.bench`` finds it next to ``service``
in a checkout's editable install. Each target is a module here with ``add_arguments(parser)`` and
``run(args)``; only the chosen one is imported. Figures are medians of several runs, with a baseline
measured in the same process. What the figures were, and when: BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import importlib

TARGETS: dict[str, tuple[str, str]] = {
    "geometry": ("bench.geometry", "rotated IoU and ONMS against a shapely loop"),
    "detector": ("bench.detector", "whole detect() latency against a RAPiD-size reference"),
    "synth": ("bench.synth", "synthetic renderer frames per second"),
    "train": ("bench.train", "training step time: channels-last and frozen stem against NCHW"),
    "tracker": ("bench.tracker", "multi-object tracker cost per frame with 50 people"),
    "pipeline": ("bench.pipeline", "daemon pipeline rates and latency"),
    "api": ("bench.api", "pipeline rates with many HTTP/WebSocket clients"),
    "zenoh": ("bench.zenoh", "hub publish cost and count latency over Zenoh (loopback)"),
    "mqtt": ("bench.mqtt", "MQTT messages per second with 4 cameras, fast and slow broker (mosquitto)"),
    "adaptation": (
        "bench.adaptation",
        "a daemon adapting a camera in the background: time to adapt, agreement, detection rate meanwhile",
    ),
    "lifecycle": (
        "bench.lifecycle",
        "one camera's auto lifecycle on a looped image folder: time to count, to proven, counts against labels",
    ),
    "video-out": (
        "bench.video_out",
        "glass-to-glass delay over RTSP and HLS; pipeline rates with RTSP and HLS clients",
    ),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = "targets: " + "; ".join(f"{k}: {v[1]}" for k, v in TARGETS.items())
    parser.add_argument("target", choices=list(TARGETS), help="what to measure")
    parser.add_argument("options", nargs=argparse.REMAINDER, help="the target's options (TARGET --help)")


def run(args: argparse.Namespace) -> int:
    from service.cli import OneLineParser

    module_name, help_text = TARGETS[args.target]
    parser = OneLineParser(prog=f"occupancy bench {args.target}", description=help_text)
    module = importlib.import_module(module_name)
    module.add_arguments(parser)
    return int(module.run(parser.parse_args(args.options)) or 0)
