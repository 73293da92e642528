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
    # Exactly what the library finds on that image with those weights, in its order, rounded.
    from models.detector import load_detector

    frame = cv2.imread(str(image))
    assert frame is not None
    found = load_detector(weights).detect(frame)
    assert len(found) > 0 and [r["image_id"] for r in results] == ["scene_a"] * len(found)
    np.testing.assert_allclose([r["bbox"] for r in results], found.boxes, atol=0.006)
    np.testing.assert_allclose([r["score"] for r in results], found.scores, atol=6e-5)
    assert min(r["score"] for r in results) >= 0.5  # the weights' counting threshold
    assert main(["detect", str(image), "--weights", str(weights)]) == 0
    assert capsys.readouterr().out.strip() == f"scene_a: {len(found)} people"
    # The drawing: the input with green box outlines (the scene has no green) and the count.
    drawn = cv2.imread(str(tmp_path / "out" / "scene_a.jpg"))
    assert drawn is not None and drawn.shape == (256, 256, 3)
    green = (drawn[..., 1] > 180) & (drawn[..., 0] < 100) & (drawn[..., 2] < 100)
    scene = draw_scene(SCENE_BOXES[0])
    assert not ((scene[..., 1] > 180) & (scene[..., 0] < 100) & (scene[..., 2] < 100)).any()
    assert green.sum() >= 50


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
    assert result["variant"] == "sarm-tiny" and result["input_size"] == 128 and result["frame"] == "2048x2048"
    assert (result["backend"], result["threads"], result["runs"]) == ("torch", 1, 1)
    assert "reference_forward_ms" not in result  # --no-reference
    # The counts it reports are those of the network it timed (seed 0, random init) on its frame.
    from bench.detector import _frame
    from models.detector import Detector
    from models.net import build_model

    torch.manual_seed(0)
    model = build_model("sarm-tiny").eval()
    assert result["parameters"] == sum(p.numel() for p in model.parameters())
    assert result["boxes"] == len(Detector.from_model(model, input_size=128).detect(_frame()))
    from models.teacher import load_teacher

    assert result["teacher_boxes"] == len(load_teacher(threads=1).detect(_frame()))
    assert main(["bench", "detector", "--input-size", "100"]) == 2
