"""``occupancy eval`` end to end through the real dispatcher: table, JSON, per-image, plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cli_args import flags

from models.data.formats import DetectionRecord, load_dataset, write_detections
from models.eval.evaluate import SUMMARY_KEYS
from service.cli import main


@pytest.fixture
def real_dt(real_gt_path: Path, tmp_path: Path) -> Path:
    gt = load_dataset(real_gt_path)
    rng = np.random.default_rng(3)
    records = []
    for g in gt.annotations_by_image["ytb_000001"][:80]:  # 9 people missed
        records.append(
            DetectionRecord(
                g.image_id, g.bbox + rng.normal(0, [0.5, 0.5, 0.5, 0.5, 0.5]), 0.5 + 0.5 * rng.random()
            )
        )
    records.append(
        DetectionRecord("ytb_000001", np.array([20.0, 20.0, 10.0, 10.0, 0.0]), 0.95)
    )  # FP at the top
    records.append(DetectionRecord("ytb_000001", np.array([30.0, 900.0, 10.0, 10.0, 0.0]), 0.1))  # below conf
    path = tmp_path / "dt.json"
    write_detections(path, records)
    return path


def test_json_summary_is_the_last_line(
    real_gt_path: Path, real_dt: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["eval", "--gt", str(real_gt_path), "--dt", str(real_dt), "--json", "--per-image"]
    assert main([*argv, "--conf", "0.3"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(SUMMARY_KEYS) <= set(doc)
    assert (doc["images"], doc["gt"], doc["dt"]) == (1, 89, 82)
    assert (doc["tp"], doc["fp"], doc["fn"]) == (80, 1, 9)
    assert doc["precision"] == pytest.approx(80 / 81) and doc["recall"] == pytest.approx(80 / 89)
    assert doc["count_mae"] == 8.0 and doc["count_bias"] == -8.0 and doc["count_exact"] == 0.0
    assert 0.85 < doc["ap50"] < 0.9  # recall capped at 80/89, one FP at the top
    assert doc["per_image"] == [
        {"image_id": "ytb_000001", "gt": 89, "count": 81, "error": -8, "tp": 80, "fp": 1, "fn": 9}
    ]
    # without --conf every detection in the file counts: `occupancy detect` applied its threshold already
    assert main(argv) == 0
    plain = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert plain["per_image"][0]["count"] == 82 and plain["fp"] == 2


def test_table_and_plot(
    real_gt_path: Path, real_dt: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plot = tmp_path / "pr.png"
    argv = ["eval", *flags(gt=real_gt_path, dt=real_dt, conf="0.05", plot=plot, per_image=True)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "AP50" in out and "ytb_000001" in out and "conf 0.05" in out
    assert "TP 80, FP 2" in out  # the low-score FP counts at conf 0.05
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dt.json", "pr.png"]
