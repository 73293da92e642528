"""Export: ONNX Runtime and TorchScript give PyTorch's raw outputs; the ONNX backend's detections."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from models.detector import Detector, load_detector
from models.errors import WeightsError
from models.export import META_KEY, export_model, read_onnx_meta
from models.net import build_model
from models.weights import WeightsMeta, save_weights

ort = pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def trained_like() -> torch.nn.Module:
    """A tiny model with non-trivial batch-norm statistics (as after training), in eval mode."""
    torch.manual_seed(0)
    model = build_model("sarm-tiny").train()
    with torch.no_grad():
        for _ in range(3):
            model(torch.rand(2, 3, 128, 128))
        model.heads[0].conv.bias.view(3, 6)[:, 5] = 1.0  # some confident boxes on P1
    return model.eval()


def test_export_onnx_raw_outputs_match_pytorch(trained_like: torch.nn.Module, tmp_path: Path) -> None:
    meta = WeightsMeta.for_model(trained_like, conf_threshold=0.4)
    path = export_model(trained_like, tmp_path / "m.onnx", "onnx", 128, meta=meta)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    x = torch.rand(3, 3, 128, 128)  # batch is dynamic
    with torch.no_grad():
        expected = trained_like(x)
    got = session.run(None, {"images": x.numpy()})
    assert [o.shape for o in got] == [tuple(e.shape) for e in expected]
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_allclose(a, b.numpy(), atol=1e-4, rtol=0)
    assert read_onnx_meta(path).conf_threshold == 0.4
    props = {p.key: p.value for p in __import__("onnx").load(str(path)).metadata_props}
    assert json.loads(props[META_KEY])["variant"] == "sarm-tiny"


def test_export_torchscript_raw_outputs_match_pytorch(trained_like: torch.nn.Module, tmp_path: Path) -> None:
    meta = WeightsMeta.for_model(trained_like)
    path = export_model(trained_like, tmp_path / "m.torchscript.pt", "torchscript", 128, meta=meta)
    extra = {"meta.json": ""}
    scripted = torch.jit.load(io.BytesIO(path.read_bytes()), _extra_files=extra)
    assert json.loads(extra["meta.json"])["variant"] == "sarm-tiny"
    x = torch.rand(2, 3, 128, 128)
    with torch.no_grad():
        for a, b in zip(scripted(x), trained_like(x), strict=True):
            torch.testing.assert_close(a, b, atol=1e-4, rtol=0)


def test_export_onnxruntime_backend_gives_the_same_detections(
    trained_like: torch.nn.Module, tmp_path: Path
) -> None:
    frame = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    reference = Detector.from_model(trained_like, input_size=128, conf_threshold=0.5, nms_threshold=0.4)
    expected = reference.detect(frame)
    assert len(expected) > 0
    from_model = Detector.from_model(
        trained_like, input_size=128, conf_threshold=0.5, nms_threshold=0.4, backend="onnxruntime"
    )
    meta = WeightsMeta.for_model(trained_like, conf_threshold=0.5, nms_threshold=0.4, input_size=128)
    save_weights(tmp_path / "w.pt", trained_like, meta, half=False)
    from_pt = load_detector(tmp_path / "w.pt", backend="onnxruntime")
    export_model(trained_like, tmp_path / "w.onnx", "onnx", 128, meta=meta)
    from_onnx = load_detector(tmp_path / "w.onnx", backend="onnxruntime")
    for detector in (from_model, from_pt, from_onnx):
        got = detector.detect(frame)
        assert len(got) == len(expected)
        # near-equal scores may swap places: match each box to its nearest counterpart
        dist = np.linalg.norm(got.boxes[:, None, :2] - expected.boxes[None, :, :2], axis=2)
        nearest = dist.argmin(axis=1)
        assert sorted(nearest.tolist()) == list(range(len(expected)))
        np.testing.assert_allclose(got.boxes, expected.boxes[nearest], atol=1e-2)
        np.testing.assert_allclose(got.scores, expected.scores[nearest], atol=1e-4)
    with pytest.raises(WeightsError, match="exported for input size 128"):
        load_detector(tmp_path / "w.onnx", backend="onnxruntime", input_size=256)
    with pytest.raises(WeightsError, match="backend='onnxruntime'"):
        load_detector(tmp_path / "w.onnx")


def test_export_onnx_without_metadata_is_refused(trained_like: torch.nn.Module, tmp_path: Path) -> None:
    path = export_model(trained_like, tmp_path / "bare.onnx", "onnx", 128)
    with pytest.raises(WeightsError, match="without fisheye-occupancy metadata"):
        load_detector(path, backend="onnxruntime")
    (tmp_path / "junk.onnx").write_bytes(b"\x00junk")
    with pytest.raises(WeightsError, match="not a readable ONNX file"):
        load_detector(tmp_path / "junk.onnx", backend="onnxruntime")
