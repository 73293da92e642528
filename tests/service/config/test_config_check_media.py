"""``occupancy config check`` opens file sources with PyAV: not media, a truncated MP4, a good clip."""

from __future__ import annotations

from pathlib import Path

import daemon_media as dm
import pytest

from service.cli import main
from service.sources.probe import probe_media_file


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("media")
    good = dm.make_clip(root / "good.mp4", frames=15)  # written with PyAV (libx264, mp4 muxer)
    data = good.read_bytes()
    truncated = root / "truncated.mp4"
    truncated.write_bytes(data[: len(data) // 2])  # the index (moov) is written last: cut off
    text = root / "notes.mp4"
    text.write_text("meeting room camera, see the wiki\n" * 20)
    return {"good": good, "truncated": truncated, "text": text}


def write_config(tmp_path: Path, *sources: str) -> Path:
    path = tmp_path / "daemon.yaml"
    cams = "".join(f"  - id: cam{i}\n    source: {s}\n" for i, s in enumerate(sources))
    path.write_text(f"cameras:\n{cams}")
    return path


def test_probe_tells_the_cases_apart(files: dict[str, Path]) -> None:
    assert probe_media_file(files["good"]) is None
    text = probe_media_file(files["text"])
    truncated = probe_media_file(files["truncated"])
    assert text is not None and text.startswith("not a media file")
    assert truncated is not None and "moov atom not found" in truncated and "truncated" in truncated
    assert probe_media_file(files["truncated"]) == truncated  # FFmpeg's repeated message still counts
    assert probe_media_file(files["text"]) == text
    with pytest.raises(FileNotFoundError):
        probe_media_file(files["good"].with_name("absent.mp4"))


def test_check_rejects_a_text_file_named_mp4(
    files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = write_config(tmp_path, str(files["good"]), str(files["text"]))
    assert main(["config", "check", str(config)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and "ok" not in captured.out
    assert err.startswith(f"occupancy config: error: {config}:5:13: cameras[1].source: {files['text']}: ")
    assert err.endswith("not a media file (FFmpeg recognises no format in its content)")


def test_check_says_truncated_for_an_mp4_cut_before_its_index(
    files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = write_config(tmp_path, str(files["truncated"]))
    assert main(["config", "check", str(config)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"{config}:3:13: cameras[0].source: {files['truncated']}: truncated" in err
    assert "moov atom not found" in err and "not a media file" not in err


def test_check_passes_a_real_clip_and_only_notes_a_file_absent_here(
    files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    absent = tmp_path / "elsewhere.mp4"
    config = write_config(tmp_path, str(files["good"]), str(absent), "rtsp://10.0.0.5/stream1")
    assert main(["config", "check", str(config)]) == 0
    out = capsys.readouterr().out
    assert "ok, 3 camera(s)" in out
    assert "cam0: file" in out and "(video ok)" in out
    assert "not found here" in out
