"""The one ``occupancy bench`` registry (``bench.TARGETS``) names modules that follow the command
protocol, and ``occupancy bench`` finds the checkout's benches, or says in one line that there are none."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import service.cli.bench
from bench import TARGETS
from service.cli import OneLineParser, main


@pytest.mark.parametrize("target", list(TARGETS))
def test_every_bench_target_follows_the_protocol(target: str) -> None:
    module = importlib.import_module(TARGETS[target][0])
    parser = OneLineParser(prog=f"occupancy bench {target}")
    module.add_arguments(parser)
    assert callable(module.run)
    assert "--json" in parser.format_help()


def test_the_installed_script_finds_the_checkouts_benches(tmp_path: Path) -> None:
    """The console script of the editable install, run away from the checkout: its targets listed."""
    script = Path(sys.executable).with_name("occupancy")
    done = subprocess.run(
        [str(script), "bench", "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert all(target in done.stdout for target in TARGETS)


def test_without_a_checkout_bench_says_so_in_one_line(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(service.cli.bench, "CHECKOUT", tmp_path)  # an installed wheel: no bench/ beside
    assert main(["bench", "pipeline", "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "checkout" in err, err
