"""The one ``occupancy`` dispatcher and the one ``occupancy bench`` registry name modules that exist and
follow the command protocol (``add_arguments(parser)``, ``run(args)``), wherever they live."""

from __future__ import annotations

import argparse
import importlib

import pytest

from service.cli import COMMANDS, OneLineParser, build_parser
from service.cli.bench import TARGETS


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_command_module_fills_its_parser(name: str) -> None:
    parser = build_parser([name])
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert sub.choices[name].get_default("_run") is not None


@pytest.mark.parametrize("target", list(TARGETS))
def test_every_bench_target_follows_the_protocol(target: str) -> None:
    module = importlib.import_module(TARGETS[target][0])
    parser = OneLineParser(prog=f"occupancy bench {target}")
    module.add_arguments(parser)
    assert callable(module.run)
    assert "--json" in parser.format_help()


def test_model_tools_live_beside_the_library() -> None:
    assert {n for n, (m, _) in COMMANDS.items() if m.startswith("models.cli.")} == {
        "train",
        "synth",
        "eval",
        "export",
    }
    assert {t for t, (m, _) in TARGETS.items() if m.startswith("models.bench.")} >= {
        "geometry",
        "detector",
        "synth",
        "train",
    }
