"""The one ``occupancy`` dispatcher names modules that exist and follow the command protocol
(``add_arguments(parser)``, ``run(args)``), wherever they live."""

from __future__ import annotations

import argparse

import pytest

from service.cli import COMMANDS, build_parser


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_command_module_fills_its_parser(name: str) -> None:
    parser = build_parser([name])
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert sub.choices[name].get_default("_run") is not None


def test_model_tools_live_beside_the_library() -> None:
    assert {n for n, (m, _) in COMMANDS.items() if m.startswith("models.cli.")} == {
        "train",
        "synth",
        "eval",
        "export",
    }
