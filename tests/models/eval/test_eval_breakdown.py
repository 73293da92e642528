"""``models.eval.breakdown``: found / loose / missed by size, radius, condition and visibility; the
CLI's tables."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from eval_support import dets, make_dataset

from models.data.formats import write_dataset, write_detections
from models.eval import RenderMetadata, breakdown, evaluate, load_render_metadata
from models.eval.breakdown import Disc, bin_labels
from service.cli import main

# 200 x 200 images, disc centre (100, 100), radius 100.
NEAR = [100.0, 110.0, 20.0, 40.0, 0.0]  # radius 0.1, size sqrt(800) = 28.3 -> "24-32"
RIM = [100.0, 190.0, 20.0, 40.0, 0.0]  # radius 0.9
BIG = [100.0, 50.0, 60.0, 100.0, 0.0]  # radius 0.5, size 77.5 -> "64-96"


def _shift(box: list[float], dx: float) -> list[float]:
    return [box[0] + dx, *box[1:]]


@pytest.fixture
def scene() -> tuple:
    gt = make_dataset(
        {
            "a": [NEAR, RIM, BIG, ([30.0, 100.0, 20.0, 40.0, 0.0], {"ignore": True})],
            "b": [RIM],
        },
        size=(200, 200),
    )
    detections = dets(
        ("a", NEAR, 0.9),  # found
        ("a", _shift(RIM, 8.0), 0.8),  # IoU 12/28 = 0.43: loose
        ("a", BIG, 0.1),  # below conf: BIG is missed
        ("a", [30.0, 100.0, 20.0, 40.0, 0.0], 0.9),  # on the ignored gt: counts neither way
        ("b", [20.0, 20.0, 10.0, 10.0, 0.0], 0.7),  # a false positive; b's person is missed
    )
    return gt, detections


def test_each_person_is_found_loose_or_missed_in_its_bins(scene: tuple) -> None:
    gt, detections = scene
    result = breakdown(gt, detections, conf=0.5, conditions={"a": "dim", "b": "ir"})
    doc = result.summary()
    assert doc["size"]["24-32"] == {"gt": 3, "recall": pytest.approx(1 / 3), "loose": pytest.approx(1 / 3),
                                    "missed": pytest.approx(1 / 3)}  # fmt: skip
    assert doc["size"]["64-96"] == {"gt": 1, "recall": 0.0, "loose": 0.0, "missed": 1.0}
    assert doc["size"]["<16"] == {"gt": 0, "recall": None, "loose": None, "missed": None}
    assert doc["radius"]["<0.2"]["gt"] == 1 and doc["radius"]["<0.2"]["recall"] == 1.0
    assert doc["radius"][">=0.8"] == {"gt": 2, "recall": 0.0, "loose": 0.5, "missed": 0.5}
    assert doc["radius"]["0.4-0.6"]["missed"] == 1.0
    dim, ir = doc["condition"]["dim"], doc["condition"]["ir"]
    assert (dim["gt"], dim["dt"], dim["recall"], dim["precision"]) == (3, 2, pytest.approx(1 / 3), 0.5)
    assert (ir["gt"], ir["dt"], ir["recall"], ir["precision"]) == (1, 1, 0.0, 0.0)
    # the same matching as evaluate's recall at this threshold
    assert evaluate(gt, detections, conf=0.5).recall == pytest.approx(1 / 4)


def test_a_lower_threshold_finds_more_and_the_disc_moves_the_radius(scene: tuple) -> None:
    gt, detections = scene
    low = breakdown(gt, detections, conf=0.05).summary()
    assert low["size"]["64-96"]["recall"] == 1.0
    assert set(low["condition"]) == {"unknown"}
    shifted = breakdown(gt, detections, conf=0.05, discs={"a": Disc(100.0, 190.0, 100.0)}).summary()
    # image a's RIM person is now at the disc centre; NEAR (0.8) and BIG (1.4) at its rim
    assert shifted["radius"]["<0.2"] == {"gt": 1, "recall": 0.0, "loose": 1.0, "missed": 0.0}
    assert shifted["radius"][">=0.8"]["gt"] == 3


def test_visibility_groups_only_the_people_that_have_one(scene: tuple) -> None:
    gt, detections = scene
    assert "visibility" not in breakdown(gt, detections, conf=0.5).summary()
    # image a: 2 = RIM (loose), 3 = BIG (missed), 4 = the ignored person (left out)
    doc = breakdown(gt, detections, conf=0.5, visibility={2: 0.2, 3: 0.3, 4: 0.9}).summary()["visibility"]
    assert list(doc) == ["<0.15", "0.15-0.25", "0.25-0.35", "0.35-0.50", ">=0.50"]
    assert doc["0.15-0.25"] == {"gt": 1, "recall": 0.0, "loose": 1.0, "missed": 0.0}
    assert doc["0.25-0.35"] == {"gt": 1, "recall": 0.0, "loose": 0.0, "missed": 1.0}
    assert sum(group["gt"] for group in doc.values()) == 2


def test_bin_labels() -> None:
    assert bin_labels((16, 24)) == ["<16", "16-24", ">=24"]
    assert bin_labels((0.2, 0.4), 1) == ["<0.2", "0.2-0.4", ">=0.4"]


def test_conditions_and_discs_come_from_the_render_metadata(tmp_path: Path) -> None:
    path = tmp_path / "gt.json"
    doc = {
        "images": [
            {"id": "x", "file_name": "x.jpg", "width": 200, "height": 200,
             "render": {"lighting": "ir", "principal_point": [98.0, 101.0], "disc_radius_px": 95.5}},
            {"id": "y", "file_name": "y.jpg", "width": 200, "height": 200, "condition": "IRill"},
            {"id": "z", "file_name": "z.jpg", "width": 200, "height": 200},
        ],
        "annotations": [
            {"id": 7, "image_id": "x", "bbox": [50, 50, 10, 20, 0], "visibility": 0.42},
            {"id": 8, "image_id": "x", "bbox": [90, 50, 10, 20, 0]},
        ],
    }  # fmt: skip
    path.write_text(json.dumps(doc))
    found = load_render_metadata(path)
    assert found.conditions == {"x": "ir", "y": "IRill"}
    assert found.discs == {"x": Disc(98.0, 101.0, 95.5)}
    assert found.visibility == {7: 0.42}
    assert load_render_metadata(tmp_path / "missing.json") == RenderMetadata()
    (tmp_path / "broken.json").write_text("{not json")
    assert load_render_metadata(tmp_path / "broken.json") == RenderMetadata()


def test_eval_cli_prints_the_breakdown(
    scene: tuple, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gt, detections = scene
    write_dataset(tmp_path / "gt.json", gt)
    write_detections(tmp_path / "dt.json", detections)
    argv = ["eval", "--gt", str(tmp_path / "gt.json"), "--dt", str(tmp_path / "dt.json"), "--conf", "0.5"]
    assert main([*argv, "--breakdown", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["breakdown"]["radius"][">=0.8"]["loose"] == 0.5
    assert doc["recall"] == pytest.approx(1 / 4)
    assert main([*argv, "--breakdown"]) == 0
    text = capsys.readouterr().out
    assert "radius / disc" in text and ">=0.8" in text and "unknown" in text
    assert main(argv) == 0
    assert "radius / disc" not in capsys.readouterr().out
