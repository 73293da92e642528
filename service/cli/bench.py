"""``occupancy bench TARGET [OPTIONS]``: the speed figures of a checkout's top-level ``bench`` folder.

The benches are the lab, not the product: they are not in the wheel and nothing installed imports
them. A checkout's editable install maps only ``models``, ``service`` and ``clients`` (setuptools'
path finder), so ``bench`` is looked for beside ``service``, in the checkout that holds
``pyproject.toml``, which then goes on ``sys.path``. Where there is none (an installed wheel),
``occupancy bench`` says so in one line (exit 2). The targets and their options: ``bench.TARGETS``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from types import ModuleType

from service.errors import UsageError

CHECKOUT = Path(__file__).resolve().parents[2]
NO_BENCH = "the benches run from a checkout of the repository (pip install -e . there); this install has none"


def find_bench() -> ModuleType | None:
    """The checkout's ``bench`` package, or None where ``service`` is not installed from a checkout."""
    if not ((CHECKOUT / "pyproject.toml").is_file() and (CHECKOUT / "bench" / "__init__.py").is_file()):
        return None
    if str(CHECKOUT) not in sys.path:
        sys.path.insert(0, str(CHECKOUT))
    return importlib.import_module("bench")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    bench = find_bench()
    if bench is not None:
        bench.add_arguments(parser)
        return
    parser.epilog = NO_BENCH
    parser.add_argument("target", help="what to measure")
    parser.add_argument("options", nargs=argparse.REMAINDER, help="the target's options (TARGET --help)")


def run(args: argparse.Namespace) -> int:
    bench = find_bench()
    if bench is None:
        raise UsageError(NO_BENCH)
    return int(bench.run(args) or 0)
