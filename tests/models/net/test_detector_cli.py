"""``occupancy detect`` and ``occupancy export`` end to end through the console entry point."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from net_support import SCENE_BOXES, draw_scene

from service.cli import main


@pytest.fixture(scope="module")
def weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from models.net import build_model
    from models.weights import WeightsMeta, save_weights

    torch.manual_seed(0)
    model = build_model("sarm-tiny").eval()
    with torch.no_grad():
        model.heads[0].conv.bias.view(3, 6)[:, 5] = 2.0  # random weights, but some boxes to report
    path = tmp_path_factory.mktemp("cli") / "tiny.pt"
    save_weights(path, model, WeightsMeta.for_model(model, conf_threshold=0.5, nms_threshold=0.3))
    return path


def test_detector_cli_json_and_draw(
    weights: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    image = tmp_path / "scene_a.png"
    cv2.imwrite(str(image), draw_scene(SCENE_BOXES[0]))
    assert (
        main(["detect", str(image), "--weights", str(weights), "--json", "--draw", str(tmp_path / "out")])
        == 0
    )
    results = json.loads(capsys.readouterr().out)
    assert results and {r["image_id"] for r in results} == {"scene_a"}
    assert all(len(r["bbox"]) == 5 and 0.5 <= r["score"] <= 1 for r in results)
    drawn = cv2.imread(str(tmp_path / "out" / "scene_a.jpg"))
    assert drawn is not None and drawn.shape == (256, 256, 3)
    assert np.abs(drawn.astype(int) - draw_scene(SCENE_BOXES[0]).astype(int)).sum() > 0


@pytest.mark.slow
def test_detector_cli_counts_the_overfitted_scene(overfitted_tiny, tmp_path: Path, capsys) -> None:
    from models.weights import WeightsMeta, save_weights

    model, _ = overfitted_tiny
    path = tmp_path / "fit.pt"
    save_weights(path, model, WeightsMeta.for_model(model, conf_threshold=0.3, nms_threshold=0.3))
    image = tmp_path / "b.jpg"
    cv2.imwrite(str(image), draw_scene(SCENE_BOXES[1]), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert main(["detect", str(image), "--weights", str(path)]) == 0
    assert capsys.readouterr().out.strip() == f"{image.stem}: 3 people"


def test_detector_cli_unreadable_image_exits_2(weights: Path, tmp_path: Path, capsys) -> None:
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"not a jpeg")
    assert main(["detect", str(bad), "--weights", str(weights), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "broken.jpg" in captured.err and "cannot read the image" in captured.err
    assert len(captured.err.strip().splitlines()) == 1
    assert main(["detect", str(tmp_path / "missing.png"), "--weights", str(weights)]) == 2


def test_detector_cli_bad_weights_exit_2(tmp_path: Path, capsys) -> None:
    image = tmp_path / "a.png"
    cv2.imwrite(str(image), draw_scene(SCENE_BOXES[0]))
    assert main(["detect", str(image), "--weights", str(tmp_path / "none.pt")]) == 2
    assert "no such weights file" in capsys.readouterr().err


def test_export_cli_writes_onnx(weights: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "tiny.onnx"
    assert (
        main(
            [
                "export",
                "--format",
                "onnx",
                "--weights",
                str(weights),
                "--out",
                str(out),
                "--input-size",
                "128",
            ]
        )
        == 0
    )
    assert out.is_file() and "wrote" in capsys.readouterr().out
    from models.detector import load_detector

    detector = load_detector(out, backend="onnxruntime")
    assert (detector.input_size, detector.conf_threshold) == (128, 0.5)
    assert main(["export", "--format", "onnx", "--weights", str(weights), "--input-size", "100"]) == 2


def test_detector_bench_runs_and_reports_json(capsys: pytest.CaptureFixture[str]) -> None:
    args = [
        "bench",
        "detector",
        "--variant",
        "sarm-tiny",
        "--input-size",
        "128",
        "--runs",
        "1",
        "--no-reference",
        "--teacher",
        "--threads",
        "1",
    ]
    assert main([*args, "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["speedup_detect_vs_teacher"] == pytest.approx(
        result["teacher_detect_ms"] / result["detect_ms"]
    )
    assert isinstance(result["teacher_boxes"], int)
    assert result["variant"] == "sarm-tiny" and result["input_size"] == 128 and result["frame"] == "2048x2048"
    assert result["detect_ms"] > 0 and result["forward_ms"] > 0 and result["detect_no_merge_ms"] > 0
    assert isinstance(result["boxes"], int)
    assert main(["bench", "detector", "--input-size", "100"]) == 2
