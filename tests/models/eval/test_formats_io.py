"""Dataset and detection files: reading, writing (atomic), HABBOF folders, and every malformed input
refused through the real CLI with exit code 2 and one line naming the file and the item."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from eval_support import dets, make_dataset

from models.data.formats import (
    Dataset,
    GroundTruth,
    ImageRecord,
    load_dataset,
    load_detections,
    write_dataset,
    write_detections,
)
from models.errors import DataError
from service.cli import main

BOX = [100.0, 120.0, 30.0, 60.0, -20.0]


def _gt_doc(**overrides) -> dict:
    doc = {
        "images": [
            {"id": "f1", "file_name": "f1.jpg", "width": 640, "height": 480},
            {"id": 7, "file_name": "f7.jpg", "width": 640, "height": 480},
        ],
        "annotations": [
            {
                "image_id": "f1",
                "bbox": BOX,
                "category_id": 1,
                "iscrowd": 0,
                "area": 1800.0,
                "segmentation": [],
            },
            {"image_id": 7, "bbox": BOX, "ignore": 1, "person_id": 4},
        ],
        "categories": [{"id": 1, "name": "person"}],
    }
    doc.update(overrides)
    return doc


def test_reads_the_real_cepdof_style_file(real_gt_path: Path) -> None:
    ds = load_dataset(real_gt_path)
    assert len(ds) == 1 and ds.num_annotations == 89
    image = ds.images[0]
    assert (image.id, image.width, image.height) == ("ytb_000001", 1015, 1010)
    assert ds.boxes("ytb_000001").shape == (89, 5)
    assert ds.image_path("ytb_000001") == real_gt_path.parent / "ytb_000001.jpg"


def test_optional_fields_and_mixed_ids(tmp_path: Path) -> None:
    path = tmp_path / "gt.json"
    path.write_text(json.dumps(_gt_doc()))
    ds = load_dataset(path)
    assert [im.id for im in ds.images] == ["f1", 7]
    a, b = ds.annotations_by_image["f1"][0], ds.annotations_by_image[7][0]
    assert np.array_equal(a.bbox, BOX) and not a.iscrowd and not a.ignore and a.person_id is None
    assert b.ignore and b.person_id == 4
    assert ds.match_image_id("7") == 7 and ds.match_image_id("f7") == 7 and ds.match_image_id("nope") is None


def test_images_are_found_in_the_cepdof_layout(tmp_path: Path) -> None:
    (tmp_path / "annotations").mkdir()
    (tmp_path / "Lunch1").mkdir()
    (tmp_path / "Lunch1" / "f1.jpg").write_bytes(b"")
    path = tmp_path / "annotations" / "Lunch1.json"
    path.write_text(json.dumps(_gt_doc()))
    ds = load_dataset(path)
    assert ds.image_path("f1") == tmp_path / "Lunch1" / "f1.jpg"
    assert ds.image_path(7, image_dir=tmp_path) == tmp_path / "f7.jpg"
    (tmp_path / "Lunch1" / "f1.jpg").unlink()
    with pytest.raises(DataError, match=r"Lunch1.json: images\[0\].file_name 'f1.jpg': not found in"):
        ds.image_path("f1")


def test_dataset_round_trip(tmp_path: Path) -> None:
    ds = Dataset(
        [ImageRecord("a", "a.png", 10, 20), ImageRecord(3, "b.jpg", 30, 40)],
        {
            "a": [GroundTruth("a", np.array(BOX), iscrowd=True, person_id=2)],
            3: [GroundTruth(3, np.array(BOX), ignore=True), GroundTruth(3, np.array(BOX))],
        },
    )
    path = tmp_path / "out.json"
    write_dataset(path, ds)
    back = load_dataset(path)
    assert back.images == ds.images
    for image_id, anns in ds.annotations_by_image.items():
        got = back.annotations_by_image[image_id]
        assert [(g.iscrowd, g.ignore, g.person_id) for g in got] == [
            (g.iscrowd, g.ignore, g.person_id) for g in anns
        ]
        assert np.array_equal(back.boxes(image_id), ds.boxes(image_id))
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left


def test_detections_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "dt.json"
    records = dets(("a", BOX, 0.5), (3, [1, 2, 3, 4, 5], 0.25))
    write_detections(path, records)
    doc = json.loads(path.read_text())
    assert doc[0] == {"image_id": "a", "bbox": BOX, "score": 0.5}
    back = load_detections(path)
    assert [(d.image_id, d.score) for d in back] == [("a", 0.5), (3, 0.25)]
    assert np.array_equal(back[1].bbox, [1, 2, 3, 4, 5])


def test_a_refused_write_leaves_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "dt.json"
    path.write_text("old")
    with pytest.raises(DataError, match=r"dt.json: \[1\]"):
        write_detections(path, dets(("a", BOX, 0.5), ("a", [np.nan, 0, 1, 1, 0], 0.5)))
    assert path.read_text() == "old" and list(tmp_path.iterdir()) == [path]


def test_a_write_that_fails_half_way_leaves_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "gt.json"
    path.write_text("old")

    def broken_replace(src: object, dst: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        write_dataset(path, make_dataset({"a": [BOX]}))
    assert path.read_text() == "old" and list(tmp_path.iterdir()) == [path]


def test_habbof_folder(tmp_path: Path) -> None:
    folder = tmp_path / "Meeting1"
    folder.mkdir()
    (folder / "000001.txt").write_text("person 1029 1799 106 220 4\nperson 10 20 30 40 -85.5\n\n")
    (folder / "000002.txt").write_text("")
    cv2.imwrite(str(folder / "000001.jpg"), np.zeros((48, 64, 3), np.uint8))
    ds = load_dataset(folder)
    assert [im.id for im in ds.images] == ["000001", "000002"]
    assert (ds.images[0].width, ds.images[0].height) == (64, 48)
    assert (ds.images[1].width, ds.images[1].height) == (0, 0)  # no image: unknown size
    assert np.array_equal(ds.boxes("000001"), np.array([[1029, 1799, 106, 220, 4], [10, 20, 30, 40, -85.5]]))
    assert ds.boxes("000002").shape == (0, 5)
    assert ds.image_path("000001") == folder / "000001.jpg"


GOOD_DT = [{"image_id": "f1", "bbox": BOX, "score": 0.9}]


def _bad_gt(doc_or_text: object) -> tuple[object, object]:
    return doc_or_text, GOOD_DT


def _bad_dt(doc_or_text: object) -> tuple[object, object]:
    return _gt_doc(), doc_or_text


def _anns(*changes: dict) -> dict:
    doc = _gt_doc()
    for k, change in enumerate(changes):
        doc["annotations"][k].update(change)
    return doc


MALFORMED = {
    # case: (gt document or raw text, detections document or raw text, which file, item, problem)
    "gt not json": (*_bad_gt('{"images": [,]}'), "gt", "line 1 column 13", "not valid JSON"),
    "gt a list": (*_bad_gt([]), "gt", "", "expected a JSON object"),
    "gt no images": (*_bad_gt({"annotations": []}), "gt", "(top level)", "missing key 'images'"),
    "gt images not list": (*_bad_gt({"images": {}, "annotations": []}), "gt", "images", "expected a list"),
    "gt image no id": (
        *_bad_gt(_gt_doc(images=[{"file_name": "x.jpg"}])),
        "gt",
        "images[0]",
        "missing key 'id'",
    ),
    "gt float id": (*_bad_gt(_gt_doc(images=[{"id": 1.5}])), "gt", "images[0].id", "string or an integer"),
    "gt duplicate id": (
        *_bad_gt(_gt_doc(images=[{"id": "f1"}, {"id": 7}, {"id": "f1"}])),
        "gt",
        "images[2].id",
        "duplicate image id 'f1'",
    ),
    "gt negative width": (
        *_bad_gt(_gt_doc(images=[{"id": "f1", "width": -3}, {"id": 7}])),
        "gt",
        "images[0].width",
        "non-negative integer",
    ),
    "gt no bbox": (
        *_bad_gt(_gt_doc(annotations=[{"image_id": 7}])),
        "gt",
        "annotations[0]",
        "missing key 'bbox'",
    ),
    "gt bbox null": (*_bad_gt(_anns({}, {"bbox": None})), "gt", "annotations[1].bbox", "expected a list"),
    "gt bbox 4": (
        *_bad_gt(_anns({}, {"bbox": [1, 2, 3, 4]})),
        "gt",
        "annotations[1].bbox",
        "expected 5 numbers",
    ),
    "gt bbox text": (
        *_bad_gt(_anns({"bbox": [1, 2, "3", 4, 5]})),
        "gt",
        "annotations[0].bbox[2]",
        "expected a number",
    ),
    "gt bbox nan": (
        *_bad_gt(json.dumps(_gt_doc()).replace("-20.0", "NaN", 1)),
        "gt",
        "annotations[0].bbox",
        "non-finite",
    ),
    "gt negative size": (
        *_bad_gt(_anns({}, {"bbox": [1, 2, -3, 4, 5]})),
        "gt",
        "annotations[1].bbox",
        "negative size",
    ),
    "gt unknown image": (
        *_bad_gt(_anns({}, {"image_id": "zz"})),
        "gt",
        "annotations[1].image_id",
        "unknown image id 'zz'",
    ),
    "gt bad iscrowd": (*_bad_gt(_anns({"iscrowd": 2})), "gt", "annotations[0].iscrowd", "expected 0, 1"),
    "gt bad category": (
        *_bad_gt(_anns({"category_id": 5})),
        "gt",
        "annotations[0].category_id",
        "unknown category",
    ),
    "gt bad person_id": (
        *_bad_gt(_anns({"person_id": "x"})),
        "gt",
        "annotations[0].person_id",
        "integer or null",
    ),
    "dt not json": (*_bad_dt("[{"), "dt", "line 1 column 3", "not valid JSON"),
    "dt an object": (*_bad_dt({"image_id": "f1"}), "dt", "", "expected a JSON list"),
    "dt no score": (*_bad_dt([{"image_id": "f1", "bbox": BOX}]), "dt", "[0]", "missing key 'score'"),
    "dt infinite score": (
        *_bad_dt('[{"image_id": "f1", "bbox": [1, 2, 3, 4, 5], "score": Infinity}]'),
        "dt",
        "[0].score",
        "finite",
    ),
    "dt bbox 6": (
        *_bad_dt([*GOOD_DT, {"image_id": "f1", "bbox": [*BOX, 1], "score": 1}]),
        "dt",
        "[1].bbox",
        "expected 5 numbers",
    ),
    "dt unknown image": (
        *_bad_dt([*GOOD_DT, {"image_id": "nope", "bbox": BOX, "score": 1}]),
        "dt",
        "[1].image_id",
        "'nope' is not an image",
    ),
    "dt bool id": (
        *_bad_dt([{"image_id": True, "bbox": BOX, "score": 1}]),
        "dt",
        "[0].image_id",
        "string or an integer",
    ),
}


def _write(path: Path, doc: object) -> None:
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed_input_exits_2_with_one_line(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gt_doc, dt_doc, which, item, problem = MALFORMED[case]
    gt, dt = tmp_path / "gt.json", tmp_path / "dt.json"
    _write(gt, gt_doc)
    _write(dt, dt_doc)
    plot = tmp_path / "pr.png"
    assert main(["eval", "--gt", str(gt), "--dt", str(dt), "--json", "--plot", str(plot)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    bad = gt if which == "gt" else dt
    assert lines[0].startswith(f"occupancy eval: error: {bad}: {item}")
    assert problem in lines[0]
    assert not plot.exists()  # nothing written


def test_missing_files_and_folders_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dt = tmp_path / "dt.json"
    _write(dt, GOOD_DT)
    empty = tmp_path / "empty"
    empty.mkdir()
    habbof = tmp_path / "habbof"
    habbof.mkdir()
    (habbof / "000001.txt").write_text("person 1 2 3 4 5\nperson 1 2 3\n")
    cases = [
        (["--gt", str(tmp_path / "none.json"), "--dt", str(dt)], "none.json: no such file"),
        (["--gt", str(empty), "--dt", str(dt)], "found none"),
        (["--gt", str(habbof), "--dt", str(dt)], "000001.txt: line 2: expected 'person cx cy w h angle'"),
        (
            ["--gt", str(habbof), "--dt", str(dt), "--plot", str(tmp_path / "no" / "pr.png")],
            "folder does not exist",
        ),
        (["--gt", str(habbof), "--dt", str(dt), "--conf", "nan"], "--conf"),
    ]
    for argv, problem in cases:
        assert main(["eval", *argv]) == 2
        out, err = capsys.readouterr()
        assert out == "" and len(err.strip().splitlines()) == 1 and problem in err, (argv, err)
