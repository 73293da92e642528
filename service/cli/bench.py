"""``occupancy bench TARGET [OPTIONS]``: speed figures printed as a table, or JSON with ``--json``.

Each target lives in ``models.bench.<target>`` (the library's) or ``service.bench.<target>`` (the
daemon's), with ``add_arguments(parser)`` and ``run(args)``;
only the chosen one is imported. Figures are medians of several runs, with a baseline measured in the
same process.
"""

from __future__ import annotations

import argparse
import importlib

TARGETS: dict[str, tuple[str, str]] = {
    "geometry": ("models.bench.geometry", "rotated IoU and ONMS against a shapely loop"),
    "detector": ("models.bench.detector", "whole detect() latency against a RAPiD-size reference"),
    "synth": ("models.bench.synth", "synthetic renderer frames per second"),
    "train": ("models.bench.train", "training step time: channels-last and frozen stem against NCHW"),
    "tracker": ("models.bench.tracker", "multi-object tracker cost per frame with 50 people"),
    "pipeline": ("service.bench.pipeline", "daemon pipeline rates and latency"),
    "api": ("service.bench.api", "pipeline rates with many HTTP/WebSocket clients"),
    "zenoh": ("service.bench.zenoh", "hub publish cost and count latency over Zenoh (loopback)"),
    "mqtt": (
        "service.bench.mqtt",
        "MQTT messages per second with 4 cameras, fast and slow broker (mosquitto)",
    ),
    "adaptation": (
        "service.bench.adaptation",
        "a daemon adapting a camera in the background: time to adapt, agreement, detection rate meanwhile",
    ),
    "lifecycle": (
        "service.bench.lifecycle",
        "one camera's auto lifecycle on a looped image folder: time to count, to proven, counts against labels",
    ),
    "video-out": (
        "service.bench.video_out",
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
