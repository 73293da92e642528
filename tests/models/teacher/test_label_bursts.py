"""``occupancy label --burst``: the teacher's labels refined across bursts of consecutive frames,
written in CEPDOF with ``score`` and ``source``, read back by ``occupancy train`` and ``eval``; and
bad input to ``label`` exits 2 with one line."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import daemon_media as dm
import numpy as np
import pytest
from teacher_support import person_in_fisheye

from models.data.formats import load_dataset
from service.cli import main

SIZE = 512


@pytest.fixture(scope="module")
def burst(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five consecutive frames of a person turning slowly about the centre; the middle one black
    (the teacher finds nobody there)."""
    folder = tmp_path_factory.mktemp("burst")
    for k in range(5):
        image = (
            person_in_fisheye(40.0 + 2.0 * k, size=SIZE)[0] if k != 2 else np.zeros((SIZE, SIZE, 3), np.uint8)
        )
        cv2.imwrite(str(folder / f"cam_{k}.png"), image)
    return folder


def _annotations(path: Path) -> dict[str, list[dict]]:
    doc = json.loads(path.read_text())
    by_image: dict[str, list[dict]] = {i["id"]: [] for i in doc["images"]}
    for ann in doc["annotations"]:
        by_image[ann["image_id"]].append(ann)
    return by_image


def test_a_person_missed_in_a_burst_is_filled_in_and_train_and_eval_read_it(
    burst: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "labels"
    assert main(["label", str(burst), "--out", str(out), "--burst", "5", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 5 and summary["filled"] >= 1  # the person, and unsure boxes tracked too
    by_image = _annotations(out / "annotations.json")
    assert all(
        a["source"] in ("teacher", "filled") and 0.0 <= a["score"] <= 1.0
        for v in by_image.values()
        for a in v
    )
    people = {name: [a for a in anns if not a["ignore"]] for name, anns in by_image.items()}
    assert [len(people[f"cam_{k}"]) for k in range(5)] == [1, 1, 1, 1, 1]
    filled = people["cam_2"][0]
    assert filled["source"] == "filled"
    expected = person_in_fisheye(44.0, size=SIZE)[1]  # halfway between its neighbours
    assert np.hypot(filled["bbox"][0] - expected[0], filled["bbox"][1] - expected[1]) < 0.1 * expected[3]
    assert {a["score"] for anns in people.values() for a in anns} == {filled["score"]}  # the track mean
    assert all(a["source"] == "teacher" for k in (0, 1, 3, 4) for a in people[f"cam_{k}"])

    # `occupancy eval` reads the file as ground truth (the labels as detections score perfectly) ...
    dataset = load_dataset(out / "annotations.json")
    dt = [
        {"image_id": a.image_id, "bbox": a.bbox.tolist(), "score": a.score}
        for anns in dataset.annotations_by_image.values()
        for a in anns
    ]
    dt_path, conf = tmp_path / "dt.json", str(summary["conf"])
    dt_path.write_text(json.dumps(dt))
    assert (
        main(["eval", "--gt", str(out / "annotations.json"), "--dt", str(dt_path), "--conf", conf, "--json"])
        == 0
    )
    scores = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert scores["ap50"] == pytest.approx(1.0) and scores["count_mae"] == 0.0
    # ... and `occupancy train` trains on it
    tiny = ["--variant", "sarm-tiny", "--input-size", "128", "--batch", "4", "--warmup-steps", "2"]
    tiny += ["--no-pretrained", "--no-progress", "--seed", "3", "--epochs", "1"]
    run = tmp_path / "run"
    assert main(["train", "--data", str(out), "--val", str(out), "--out", str(run), *tiny]) == 0
    assert (run / "weights.pt").is_file()


def test_bursts_of_a_video_start_every_nth_frame(tmp_path: Path) -> None:
    video = dm.make_clip(tmp_path / "cam.mp4", frames=5, width=256, height=256)
    assert main(["label", str(video), "--burst", "2", "--every", "3", "--out", str(tmp_path / "v")]) == 0
    names = sorted(p.name for p in (tmp_path / "v" / "images").iterdir())
    assert names == [f"frame_{k:06d}.jpg" for k in (0, 1, 3, 4)]


def test_without_burst_every_box_is_the_teachers(burst: Path, tmp_path: Path) -> None:
    assert (
        main(["label", str(burst / "cam_0.png"), str(burst / "cam_2.png"), "--out", str(tmp_path / "o")]) == 0
    )
    anns = [a for v in _annotations(tmp_path / "o" / "annotations.json").values() for a in v]
    assert anns and all(a["source"] == "teacher" for a in anns)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["{burst}", "--burst", "0"], "--burst"),
        (["{burst}", "--burst", "3", "--every", "2"], "--every must be at least --burst"),
        (["{burst}", "--burst", "3", "--fill-fraction", "0"], "--fill-fraction"),
        (["{tmp}/empty"], "no image files there"),
        (["{tmp}/broken.mp4"], "broken.mp4: no frame could be read"),
        (["{tmp}/broken.mp4", "--burst", "3"], "broken.mp4: no frame could be read"),
    ],
)
def test_label_bad_input_exits_2_with_the_reason(
    argv: list[str], message: str, burst: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "empty").mkdir()
    # a video whose index reads but whose frames are gone: it passes the up-front check
    data = bytearray(dm.make_clip(tmp_path / "good.mp4", frames=6, width=128, height=128).read_bytes())
    start, end = data.index(b"mdat") + 4, data.index(b"moov") - 4
    data[start:end] = bytes(end - start)
    (tmp_path / "broken.mp4").write_bytes(bytes(data))
    args = [a.format(tmp=tmp_path, burst=burst) for a in argv]
    assert main(["label", *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o" / "annotations.json").exists()
