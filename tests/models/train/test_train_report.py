"""``python -m models.train.report``: the shipped weights on freshly rendered frames, with the
breakdown and with the figures written into a copy's metadata."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from models.detector import DEFAULT_WEIGHTS
from models.synth.dataset import render_dataset
from models.train import report
from models.weights import load_weights


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("rendered")
    render_dataset(folder, frames=2, size=384, seed=31, people=(3, 6), lighting="dim", progress=False)
    return folder


def test_report_gives_figures_and_a_breakdown_that_adds_up(
    rendered: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert report.main([str(DEFAULT_WEIGHTS), str(rendered), "--breakdown"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["images"] == 2 and doc["gt"] >= 6
    where = doc["breakdown"]
    assert set(where["condition"]) == {"dim"}
    assert where["condition"]["dim"]["gt"] == doc["gt"]
    assert where["condition"]["dim"]["recall"] == pytest.approx(doc["recall"])
    assert where["condition"]["dim"]["precision"] == pytest.approx(doc["precision"])
    assert sum(g["gt"] for g in where["size"].values()) == doc["gt"]
    assert sum(g["gt"] for g in where["radius"].values()) == doc["gt"]
    for group in where["radius"].values():
        if group["gt"]:
            assert group["recall"] + group["loose"] + group["missed"] == pytest.approx(1.0)


def test_write_metrics_stores_the_figures_in_the_weights(
    rendered: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    weights = tmp_path / "copy.pt"
    shutil.copyfile(DEFAULT_WEIGHTS, weights)
    assert report.main([str(weights), str(rendered), "--write-metrics", "probe"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    _, meta = load_weights(weights)
    assert meta.metrics["probe_ap50"] == pytest.approx(printed["ap50"])
    assert meta.metrics["probe_gt"] == printed["gt"]
    assert "probe_data" not in meta.metrics  # numbers only
    _, shipped = load_weights(DEFAULT_WEIGHTS)
    assert "probe_ap50" not in shipped.metrics
