"""``occupancy config check`` with a file source: zones and lines must lie inside the frame it decodes
(a real 320x240 H.264 clip through PyAV); beyond it, exit 2 with FILE:LINE:COL at the point."""

from __future__ import annotations

from pathlib import Path

import daemon_media as dm
import pytest

from service.cli import main
from service.config.bounds import outside_frame
from service.config.model import CameraConfig


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dm.make_clip(tmp_path_factory.mktemp("frame") / "wide.mp4", frames=5, width=320, height=240)


def config_text(source: Path | str) -> str:
    return f"""cameras:
  - id: lobby
    source: {source}
    zones:
      - {{id: desk, type: polygon, points: [[10, 10], [320, 10], [320, 240], [10, 240]]}}
      - {{id: sofa, type: circle, cx: 160, cy: 120, r: 500}}
    lines:
      - {{id: door, points: [[0, 200], [100, 200]], in_side: left}}
"""


def check(tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, Path, str, str]:
    path = tmp_path / "daemon.yaml"
    path.write_text(text)
    code = main(["config", "check", str(path)])
    captured = capsys.readouterr()
    return code, path, captured.out, captured.err.strip()


def test_zones_and_lines_up_to_the_frame_edge_pass(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, out, err = check(tmp_path, config_text(clip), capsys)
    assert code == 0, err
    assert "lobby: file" in out and "(video ok)" in out


@pytest.mark.parametrize(
    ("old", "new", "where", "reason"),
    [
        (  # the third vertex: line 5, the column of its [x, y]
            "[320, 240], [10, 240]]",
            "[321, 240], [10, 240]]",
            ":5:65: cameras[0].zones[0].points[2]: zone 'desk': point [321, 240]",
            "outside the 320x240 frame",
        ),
        ("cy: 120", "cy: 250", ":6:47: cameras[0].zones[1].cy: zone 'sofa': centre [160, 250]", "outside"),
        (
            "[[0, 200], [100, 200]]",
            "[[0, 200], [100, 260]]",
            ":8:39: cameras[0].lines[0].points[1]: line 'door': end [100, 260]",
            "outside the 320x240 frame",
        ),
    ],
)
def test_a_zone_or_line_beyond_the_frame_exits_2_at_its_place(
    clip: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    old: str,
    new: str,
    where: str,
    reason: str,
) -> None:
    text = config_text(clip)
    assert old in text
    code, path, out, err = check(tmp_path, text.replace(old, new), capsys)
    assert code == 2 and "ok" not in out
    assert len(err.splitlines()) == 1
    assert err.startswith(f"occupancy config: error: {path}{where}") and reason in err


def test_a_file_absent_here_is_not_held_to_any_frame(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = config_text(tmp_path / "elsewhere.mp4").replace("cy: 120", "cy: 5000")
    code, _, out, err = check(tmp_path, text, capsys)
    assert code == 0, err
    assert "not found here" in out


def test_outside_frame_names_the_first_point_beyond_it() -> None:
    camera = CameraConfig.model_validate({
        "id": "a", "source": "x",
        "zones": [{"id": "z", "type": "polygon", "points": [[0, 0], [64, 0], [64, 49]]}],
        "lines": [{"id": "d", "points": [[65, 0], [0, 0]]}],
    })  # fmt: skip
    assert outside_frame(camera, 64, 49) is not None and outside_frame(camera, 65, 49) is None
    found = outside_frame(camera, 64, 48)
    assert found is not None and found.loc == ("zones", 0, "points", 2) and "[64, 49]" in found.reason
    camera.zones = []
    line = outside_frame(camera, 64, 48)
    assert line is not None and line.loc == ("lines", 0, "points", 0)
