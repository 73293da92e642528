"""``occupancy bench TARGET``: speed figures printed as a table, or JSON with ``--json``.

Each target lives in ``service.bench.<target>`` with ``add_arguments(parser)`` and ``run(args)``.
Figures are medians of several runs, with a baseline measured in the same process.
"""

from __future__ import annotations

import argparse
import importlib

TARGETS: dict[str, tuple[str, str]] = {
    "geometry": ("service.bench.geometry", "rotated IoU and ONMS against a shapely loop"),
    "detector": ("service.bench.detector", "whole detect() latency against a RAPiD-size reference"),
    "synth": ("service.bench.synth", "synthetic renderer frames per second"),
    "pipeline": ("service.bench.pipeline", "daemon pipeline rates and latency"),
    "api": ("service.bench.api", "pipeline rates with many HTTP/WebSocket clients"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="target", metavar="TARGET", required=True, parser_class=type(parser))
    for name, (module_name, help_text) in TARGETS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            if err.name != module_name:
                raise
            continue  # not built in this installation
        target = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(target)
        target.set_defaults(_bench=module.run)


def run(args: argparse.Namespace) -> int:
    return int(args._bench(args) or 0)
