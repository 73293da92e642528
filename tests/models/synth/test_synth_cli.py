"""``occupancy synth`` through the real dispatcher: output on good input, exit 2 on bad input."""

from __future__ import annotations

import json
from pathlib import Path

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


def test_writes_frames_and_annotations(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    assert (
        main(
            [
                "synth",
                "--out",
                str(out),
                "--frames",
                "2",
                "--size",
                "128",
                "--people",
                "2-3",
                "--lighting",
                "ir",
                "--quiet",
            ]
        )
        == 0
    )
    assert capsys.readouterr().out.strip().endswith("annotations.json")
    doc = json.loads((out / "annotations.json").read_text())
    assert [im["render"]["lighting"] for im in doc["images"]] == ["ir", "ir"]
    assert doc["info"]["rooms"] is None
    assert sorted(p.name for p in (out / "images").iterdir()) == ["synth_000000.jpg", "synth_000001.jpg"]


def test_bench_prints_frames_per_second(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["bench", "synth", "--size", "128", "--frames", "2", "--runs", "1", "--people", "1-2", "--json"])
        == 0
    )
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["size"] == 128
    assert set(doc["fps"]) == {"random_scenes", "sequence", "room_and_develop_only"}
    assert all(v > 0 for v in doc["fps"].values())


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
    from models.synth.room import STYLES
    from service.cli.synth import STYLES as CLI_STYLES

    assert CLI_STYLES == STYLES
