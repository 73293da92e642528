"""The configs users copy pass `occupancy config check`: deploy/'s daemon configs (the example, the
compose file's) and the README's first-camera file."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from service.cli import main

REPO = Path(__file__).resolve().parents[3]
DEPLOY = REPO / "deploy"
DAEMON_CONFIGS = ["config.example.yaml", "compose.config.yaml"]
"""deploy/'s other YAML files are not daemon configs: compose.yaml (Docker), aggregate.example.yaml
(``occupancy aggregate``, checked in tests/integration/test_deploy_files.py)."""


def test_every_yaml_in_deploy_is_accounted_for() -> None:
    others = {"compose.yaml", "aggregate.example.yaml"}
    assert {p.name for p in DEPLOY.glob("*.yaml")} == set(DAEMON_CONFIGS) | others


@pytest.mark.parametrize("name", DAEMON_CONFIGS)
def test_deploy_config_passes_config_check(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", str(DEPLOY / name)]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "camera(s)" in out and "secret" not in out  # the RTSP passwords in the examples are not printed


def test_the_readme_first_camera_config_passes_config_check(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## Your first camera") :]
    block = re.search(r"```yaml\n(.*?)```", section, re.DOTALL)
    assert block is not None, "README: no yaml block under 'Your first camera'"
    config = tmp_path / "config.yaml"
    config.write_text(block.group(1), encoding="utf-8")
    assert main(["config", "check", str(config)]) == 0, capsys.readouterr().err
    assert "1 camera(s)" in capsys.readouterr().out
