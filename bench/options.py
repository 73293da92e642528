"""The options every ``occupancy bench`` target shares, written once: ``--runs`` (how many timed runs
the median is taken over) and ``--json``."""

from __future__ import annotations

import argparse


def add_runs(parser: argparse.ArgumentParser, default: int, help: str) -> None:
    parser.add_argument("--runs", type=int, default=default, help=help)


def add_json(parser: argparse.ArgumentParser, *, last_line: bool = False) -> None:
    """``--json``: one JSON object on stdout (``last_line``: after the table, as its last line)."""
    help = "print one JSON object as the last line" if last_line else "print one JSON object"
    parser.add_argument("--json", action="store_true", help=help)
