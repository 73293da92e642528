"""``occupancy synth`` through the real dispatcher: output on good input, exit 2 on bad input."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from service.cli import main


@pytest.mark.parametrize(
    "argv",
    [
        ["--frames", "0"],
        ["--frames", "x"],
        ["--people", "5-2"],
        ["--people", "many"],
        ["--lighting", "sunny"],
        ["--size", "20"],
        ["--jpeg-quality", "300"],
        ["--fps", "-1"],
        ["--rooms", "kitchen"],
        ["--rooms", ","],
    ],
)
def test_bad_arguments_exit_2_with_one_line(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        code = main(["synth", "--out", str(tmp_path), *argv])
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err and len(err.splitlines()) == 1
    assert not (tmp_path / "annotations.json").exists()


def test_missing_output_and_bad_video_name_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", "--frames", "1"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["synth", "--video", str(tmp_path / "clip.avi")]) == 2
    assert ".mp4" in capsys.readouterr().err
    assert main(["synth", "--video", str(tmp_path / "clip.mp4"), "--size", "255"]) == 2


def _synth(out: Path, *extra: str) -> dict[str, Any]:
    """``occupancy synth`` of two 128 px frames of 2-3 people into ``out``; its annotations."""
    argv = ["synth", "--out", str(out), "--frames", "2", "--size", "128", "--people", "2-3", "--quiet"]
    assert main([*argv, *extra]) == 0
    return json.loads((out / "annotations.json").read_text())


def test_writes_frames_and_annotations(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import cv2

    out = tmp_path / "ds"
    doc = _synth(out, "--lighting", "ir", "--seed", "5")
    assert capsys.readouterr().out.strip() == str(out / "annotations.json")
    assert [im["render"]["lighting"] for im in doc["images"]] == ["ir", "ir"]
    assert doc["info"]["rooms"] is None and doc["info"]["seed"] == 5 and doc["info"]["people"] == [2, 3]
    assert sorted(p.name for p in (out / "images").iterdir()) == ["synth_000000.jpg", "synth_000001.jpg"]
    for im in doc["images"]:  # every image file parses, at the size the JSON gives
        image = cv2.imread(str(out / im["file_name"]))
        assert image is not None and image.shape == (im["height"], im["width"], 3) == (128, 128, 3)
    # Every annotation belongs to an image, has its person once, and its centre lies in the image.
    ids = {im["id"] for im in doc["images"]}
    anns = doc["annotations"]
    assert anns and {a["image_id"] for a in anns} <= ids
    for image_id in ids:
        people = [a["person_id"] for a in anns if a["image_id"] == image_id]
        assert len(people) == len(set(people))
    for a in anns:
        cx, cy, w, h, angle = a["bbox"]
        assert 0 <= cx < 128 and 0 <= cy < 128 and w > 0 and h >= 4 and -90 <= angle < 90
        assert a["area"] == pytest.approx(w * h, abs=0.01)
    # Same seed, same bytes; another seed, other pictures.
    again = _synth(tmp_path / "again", "--lighting", "ir", "--seed", "5")
    assert again == doc
    for im in doc["images"]:
        name = im["file_name"]
        assert (tmp_path / "again" / name).read_bytes() == (out / name).read_bytes()
    _synth(tmp_path / "other", "--lighting", "ir", "--seed", "6")
    name = doc["images"][0]["file_name"]
    assert (tmp_path / "other" / name).read_bytes() != (out / name).read_bytes()


def test_bench_prints_frames_per_second(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["bench", "synth", "--size", "128", "--frames", "2", "--runs", "1", "--people", "1-2", "--json"])
        == 0
    )
    lines = capsys.readouterr().out.strip().splitlines()
    doc = json.loads(lines[-1])
    assert doc["size"] == 128
    assert lines[0] == "synthetic renderer at 128x128, people 1-2, median of 1 runs x 2 frames"
    assert (
        set(doc["fps"])
        == set(doc["fps_per_cpu_second"])
        == {"random_scenes", "sequence", "room_and_develop_only"}
    )
    assert set(doc["stage_ms"]) == {"make_scene", "place_people", "draw"}
    # The table shows the JSON's figures, one row a workload, in the order of the JSON.
    rows = [line.split()[-2:] for line in lines[2:5]]
    assert rows == [[f"{doc['fps'][k]:.2f}", f"{doc['fps_per_cpu_second'][k]:.2f}"] for k in doc["fps"]]
    assert main(["bench", "synth", "--size", "32"]) == 2


def test_rooms_limits_the_room_styles(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "halls"
    argv = ["synth", "--out", str(out), "--frames", "4", "--size", "128", "--people", "1-2", "--quiet"]
    assert main([*argv, "--rooms", "hall,lounge"]) == 0
    capsys.readouterr()
    doc = json.loads((out / "annotations.json").read_text())
    styles = [im["render"]["style"] for im in doc["images"]]
    assert set(styles) <= {"hall", "lounge"}
    assert doc["info"]["rooms"] == ["hall", "lounge"]
    assert main([*argv, "--rooms", "hall"]) == 0
    halls = json.loads((out / "annotations.json").read_text())["images"]
    assert [im["render"]["style"] for im in halls] == ["hall"] * 4
    assert all(max(im["render"]["room_m"][:2]) >= 10 for im in halls)


def test_the_cli_knows_the_renderers_room_styles() -> None:
    from models.cli.synth import STYLES as CLI_STYLES
    from models.synth.room import STYLES

    assert CLI_STYLES == STYLES
