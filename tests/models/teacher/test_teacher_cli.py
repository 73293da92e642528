"""``occupancy detect --detector teacher`` and ``occupancy label`` through the console entry point."""

from __future__ import annotations

import json
from pathlib import Path

import av
import cv2
import numpy as np
import pytest
from teacher_support import person_in_fisheye

from models.data.formats import load_dataset
from service.cli import main


@pytest.fixture(scope="module")
def frames(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of two fisheye frames with one person each, and a black one."""
    folder = tmp_path_factory.mktemp("frames")
    for name, theta in (("north_east", 40.0), ("south", 180.0)):
        cv2.imwrite(str(folder / f"{name}.png"), person_in_fisheye(theta, size=768)[0])
    cv2.imwrite(str(folder / "empty.png"), np.zeros((768, 768, 3), np.uint8))
    return folder


def _video(path: Path, frames: list[np.ndarray]) -> Path:
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=5)
        stream.width, stream.height, stream.pix_fmt = frames[0].shape[1], frames[0].shape[0], "yuv420p"
        for image in frames:
            out.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="bgr24")))
        out.mux(stream.encode())
    return path


def test_detect_with_the_teacher_prints_cepdof_results(
    frames: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["detect", "--detector", "teacher", str(frames), "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    by_image: dict[str, list[dict]] = {}
    for r in results:
        by_image.setdefault(r["image_id"], []).append(r)
        assert len(r["bbox"]) == 5 and 0.0 <= r["score"] <= 1.0
    assert "empty" not in by_image
    for name, theta in (("north_east", 40.0), ("south", 180.0)):
        best = max(by_image[name], key=lambda r: r["score"])
        expected = person_in_fisheye(theta, size=768)[1]
        assert np.hypot(best["bbox"][0] - expected[0], best["bbox"][1] - expected[1]) < 0.1 * expected[2]


def test_detect_reads_a_video_and_names_frames_by_index(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    image = person_in_fisheye(90.0, size=512)[0]
    video = _video(tmp_path / "clip.mp4", [image] * 6)
    assert main(["detect", "--detector", "teacher", str(video), "--every", "2", "--json"]) == 0
    ids = sorted({r["image_id"] for r in json.loads(capsys.readouterr().out)})
    assert ids == ["frame_000000", "frame_000002", "frame_000004"]


def test_detect_teacher_refuses_sarm_options(frames: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["detect", "--detector", "teacher", "--input-size", "320", str(frames)]) == 2
    assert "--input-size" in capsys.readouterr().err


def test_label_writes_a_dataset_that_train_and_eval_read(
    frames: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "labels"
    assert main(["label", str(frames), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 3 and summary["people"] == 2
    dataset = load_dataset(out / "annotations.json")
    assert sorted(i.id for i in dataset.images) == ["empty", "north_east", "south"]
    for image in dataset.images:
        assert cv2.imread(str(out / image.file_name)).shape == (768, 768, 3)
    sure = [a for anns in dataset.annotations_by_image.values() for a in anns if not a.ignore]
    assert len(sure) == 2 and all(a.score is not None and a.score >= summary["conf"] for a in sure)
    unsure = [a for anns in dataset.annotations_by_image.values() for a in anns if a.ignore]
    assert all(summary["floor"] <= a.score < summary["conf"] for a in unsure)

    from models.data.dataset import read_frames

    _, training = read_frames(out)  # what `occupancy train --data` reads
    assert sum(len(f.boxes) for f in training) == 2

    # the teacher's own detections score perfectly against its labels
    assert main(["detect", "--detector", "teacher", str(frames), "--json"]) == 0
    dt = tmp_path / "dt.json"
    dt.write_text(capsys.readouterr().out)
    assert main(["eval", "--gt", str(out / "annotations.json"), "--dt", str(dt), "--json"]) == 0
    scores = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert scores["ap50"] == pytest.approx(1.0)
    assert scores["count_mae"] == 0.0


def test_label_a_video_every_nth_frame(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    video = _video(tmp_path / "cam.mp4", [person_in_fisheye(t, size=512)[0] for t in (0, 60, 120, 180)])
    assert main(["label", str(video), "--every", "2", "--out", str(tmp_path / "v")]) == 0
    names = sorted(p.name for p in (tmp_path / "v" / "images").iterdir())
    assert names == ["frame_000000.jpg", "frame_000002.jpg"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["missing_folder", "--out", "{tmp}/o"], "no such file or folder"),
        (["{frames}", "--out", "{tmp}/o", "--every", "0"], "--every"),
        (["{frames}", "--out", "{tmp}/o", "--floor", "0.9"], "--floor"),
        (["{frames}", "--out", "{tmp}/o", "--conf", "1.5"], "--conf"),
        (["{tmp}/not_a_video.mp4", "--out", "{tmp}/o"], "not_a_video.mp4"),
    ],
)
def test_label_bad_input_exits_2_with_one_line(
    argv: list[str], message: str, frames: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "not_a_video.mp4").write_bytes(b"this is not a video")
    args = [a.format(tmp=tmp_path, frames=frames) for a in argv]
    assert main(["label", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o" / "annotations.json").exists()


def test_label_does_not_overwrite_without_force(
    frames: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "annotations.json").write_text("{}")
    assert main(["label", str(frames / "empty.png"), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "annotations.json").read_text() == "{}"
    assert main(["label", str(frames / "empty.png"), "--out", str(out), "--force"]) == 0
    assert len(load_dataset(out / "annotations.json").images) == 1
