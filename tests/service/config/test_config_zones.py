"""``occupancy config check`` on zones and lines: bad ones exit 2 with FILE:LINE:COL."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.cli import main

GOOD = """cameras:
  - id: lobby
    source: rtsp://cam/stream
    zones:
      - {id: desk, type: polygon, points: [[10, 10], [200, 10], [200, 100]]}
      - {id: sofa, type: circle, cx: 300, cy: 300, r: 50}
    lines:
      - {id: door, points: [[0, 400], [0, 600]], in_side: left}
"""


@pytest.mark.parametrize(
    ("old", "new", "where", "message"),
    [
        ("[[0, 400], [0, 600]]", "[[0, 400], [0, 400]]", ":8:", "zero length"),
        ("cx: 300", "cx: -300", ":6:", "outside the image"),
        ("id: sofa", "id: desk", ":4:", "'desk' appears twice"),
    ],
)
def test_config_check_refuses_bad_zones_and_lines(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, where: str, message: str
) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(GOOD)
    assert main(["config", "check", str(path)]) == 0
    capsys.readouterr()
    path.write_text(GOOD.replace(old, new))
    assert main(["config", "check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{path}{where}" in err and message in err
