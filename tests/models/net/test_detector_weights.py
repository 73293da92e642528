"""Weights files: round trip, size, and a clear ``WeightsError`` for every kind of bad file."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

import models.detector as detector_module
from models.detector import load_detector
from models.errors import WeightsError
from models.net import build_model
from models.weights import WeightsMeta, load_weights, save_weights


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = build_model("sarm-tiny")
    path = tmp_path_factory.mktemp("weights") / "tiny.pt"
    save_weights(path, model, WeightsMeta.for_model(model, metrics={"ap50": 0.5}))
    return path


def test_detector_weights_round_trip(saved: Path) -> None:
    state, meta = load_weights(saved, expect_variant="sarm-tiny")
    assert meta.variant == "sarm-tiny" and meta.metrics == {"ap50": 0.5} and len(meta.sha256) == 64
    assert meta.created.endswith("Z")
    model = build_model("sarm-tiny")
    model.load_state_dict(state)
    assert all(v.dtype == torch.float32 for v in state.values() if v.is_floating_point())
    assert not list(saved.parent.glob(".*.tmp"))  # atomic write left nothing behind


def test_detector_weights_edge_variant_file_is_small(tmp_path: Path) -> None:
    model = build_model("sarm-mobilenetv2")
    save_weights(tmp_path / "edge.pt", model, WeightsMeta.for_model(model))
    assert (tmp_path / "edge.pt").stat().st_size < 30e6


def test_detector_weights_missing_file(tmp_path: Path) -> None:
    with pytest.raises(WeightsError, match="no such weights file"):
        load_detector(tmp_path / "nope.pt")


def test_detector_weights_no_bundled_default(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(detector_module, "DEFAULT_WEIGHTS", tmp_path / "default.pt")
    with pytest.raises(WeightsError, match=r"no bundled weights at .*occupancy train"):
        load_detector()


def test_detector_weights_corrupt_bytes(saved: Path, tmp_path: Path) -> None:
    data = bytearray(saved.read_bytes())
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(WeightsError, match="not a readable weights file"):
        load_weights(bad)
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(WeightsError, match="not a readable weights file") as err:
        load_detector(tmp_path / "text.pt")
    assert "\n" not in str(err.value)


def test_detector_weights_checksum_mismatch(saved: Path, tmp_path: Path) -> None:
    blob = torch.load(saved, weights_only=True)
    name = next(k for k, v in blob["state_dict"].items() if v.is_floating_point())
    blob["state_dict"][name] = blob["state_dict"][name] + 1
    edited = tmp_path / "edited.pt"
    torch.save(blob, edited)
    with pytest.raises(WeightsError, match="checksum mismatch"):
        load_weights(edited)


def test_detector_weights_other_variant(saved: Path) -> None:
    with pytest.raises(WeightsError, match="variant 'sarm-tiny', not 'sarm-mobilenetv2'"):
        load_detector(saved, variant="sarm-mobilenetv2")


def test_detector_weights_missing_metadata(tmp_path: Path) -> None:
    plain = tmp_path / "plain.pt"
    torch.save(build_model("sarm-tiny").state_dict(), plain)
    with pytest.raises(WeightsError, match="missing metadata"):
        load_weights(plain)
    blob = {"format": "fisheye-occupancy-weights", "meta": {"variant": "sarm-tiny"}, "state_dict": {}}
    torch.save(blob, plain)
    with pytest.raises(WeightsError, match="metadata lacks"):
        load_weights(plain)
