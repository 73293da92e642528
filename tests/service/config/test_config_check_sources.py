"""``occupancy config check`` beyond file sources: image folders and globs (their first image, always)
and live RTSP streams (one decoded frame, only with ``--probe-live``) give the frame that zones and
lines must lie inside; a source that does not play exits 2 at its ``source:`` with credentials removed.

The live tests use the real GStreamer RTSP test camera (``tests/support/rtsp_camera.py``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import daemon_media as dm
import numpy as np
import pytest
from rtsp_camera import RtspCamera

from service.cli import main

USER, PASSWORD = "viewer", "hunter22-secret"

NO_CAMERA = "GStreamer RTSP server (gi) is not installed"


def write_image(path: Path, width: int, height: int) -> None:
    assert cv2.imwrite(str(path), np.full((height, width, 3), 90, dtype=np.uint8))


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``frame_2.jpg`` (320x240) plays first; ``frame_10.jpg`` (640x480) sorts first by plain text."""
    root = tmp_path_factory.mktemp("images")
    write_image(root / "frame_2.jpg", 320, 240)
    write_image(root / "frame_10.jpg", 640, 480)
    write_image(root / "frame_3.png", 640, 480)
    return root


def config_text(source: Path | str, *, point: str = "[320, 10]", extra: str = "") -> str:
    return f"""cameras:
  - id: lobby
    source: {source}
    zones:
      - {{id: desk, type: polygon, points: [[10, 10], {point}, [320, 240]]}}
    lines:
      - {{id: door, points: [[0, 200], [100, 200]], in_side: left}}
{extra}"""


def check(
    tmp_path: Path, text: str, capfd: pytest.CaptureFixture[str], *flags: str
) -> tuple[int, Path, str, str]:
    path = tmp_path / "daemon.yaml"
    path.write_text(text)
    code = main(["config", "check", str(path), *flags])
    captured = capfd.readouterr()  # file descriptors too: anything FFmpeg itself would print
    return code, path, captured.out, captured.err.strip()


def column(text: str, line: int, fragment: str) -> str:
    """``LINE:COL`` (1-based) of ``fragment`` on ``line`` of ``text``."""
    return f"{line}:{text.splitlines()[line - 1].index(fragment) + 1}"


# -- image folders and globs -------------------------------------------------------------------


def test_a_zone_beyond_the_first_image_exits_2_at_the_point(
    folder: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    # [330, 10] lies inside frame_10.jpg's 640x480 but not inside frame_2.jpg, the one played first
    text = config_text(folder, point="[330, 10]")
    code, path, out, err = check(tmp_path, text, capfd)
    assert code == 2 and "ok" not in out
    assert len(err.splitlines()) == 1
    where = column(text, 5, "[330, 10]")
    assert err == (
        f"occupancy config: error: {path}:{where}: cameras[0].zones[0].points[1]: "
        "zone 'desk': point [330, 10] is outside the 320x240 frame"
    )


def test_a_glob_is_held_to_its_first_image_too(
    folder: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    text = config_text(f"{folder}/*.png", point="[330, 10]")  # only frame_3.png: 640x480
    code, _, out, err = check(tmp_path, text, capfd)
    assert code == 0, err
    assert "lobby: images" in out and "(first image 640x480 ok)" in out
    code, path, _, err = check(tmp_path, text.replace("[330, 10]", "[650, 10]"), capfd)
    assert code == 2
    assert f"{path}:{column(text, 5, '[330, 10]')}: cameras[0].zones[0].points[1]:" in err
    assert "outside the 640x480 frame" in err


def test_a_good_folder_passes_and_a_live_source_is_only_noted(
    folder: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    port = dm.free_port()  # nobody listens: without --probe-live it must not be opened
    extra = f"  - id: door\n    source: rtsp://{USER}:{PASSWORD}@127.0.0.1:{port}/cam\n"
    code, _, out, err = check(tmp_path, config_text(folder, extra=extra), capfd)
    assert code == 0, err
    assert "ok, 2 camera(s)" in out
    assert f"lobby: images {folder} (first image 320x240 ok)" in out
    assert f"door: rtsp rtsp://***@127.0.0.1:{port}/cam (live: not probed (--probe-live))" in out
    assert PASSWORD not in out + err


def test_an_empty_folder_exits_2_at_its_source(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "frames"
    empty.mkdir()
    (empty / "README.txt").write_text("no images yet\n")  # not an image: the folder is still empty
    code, path, out, err = check(tmp_path, config_text(empty), capfd)
    assert code == 2 and "ok" not in out
    assert err.startswith(
        f"occupancy config: error: {path}:3:13: cameras[0].source: {empty}: an empty folder"
    )


def test_a_glob_matching_nothing_and_an_unreadable_first_image_exit_2(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    code, path, _, err = check(tmp_path, config_text(f"{frames}/*.jpg"), capfd)
    assert code == 2
    assert (
        err
        == f"occupancy config: error: {path}:3:13: cameras[0].source: {frames}/*.jpg: no image files match"
    )
    (frames / "frame_1.jpg").write_text("not a jpeg\n")
    write_image(frames / "frame_2.jpg", 320, 240)
    code, path, _, err = check(tmp_path, config_text(frames), capfd)
    assert code == 2
    assert err.endswith(
        f"{path}:3:13: cameras[0].source: {frames}: the first image frame_1.jpg is not a readable image"
    )


def test_a_folder_absent_here_is_only_noted(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    text = config_text(f"{tmp_path}/elsewhere/*.jpg", point="[5000, 10]")
    code, _, out, err = check(tmp_path, text, capfd)
    assert code == 0, err
    assert "not found here: not probed" in out


# -- live sources: --probe-live against the real RTSP test camera -------------------------------


@pytest.fixture(scope="module")
def camera() -> Iterator[RtspCamera]:
    if not RtspCamera.available():
        pytest.skip(NO_CAMERA)
    with RtspCamera(dm.free_port(), size=(320, 240), user=USER, password=PASSWORD) as cam:
        yield cam


@pytest.mark.rtsp
@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_probe_live_exits_2_for_a_line_end_beyond_the_stream_frame(
    camera: RtspCamera, tmp_path: Path, capfd: pytest.CaptureFixture[str], transport: str
) -> None:
    text = (
        config_text(camera.url).replace("[100, 200]]", "[100, 250]]") + f"    rtsp_transport: {transport}\n"
    )
    code, path, out, err = check(tmp_path, text, capfd, "--probe-live")
    assert code == 2 and "ok" not in out
    assert err.splitlines()[-1] == (
        f"occupancy config: error: {path}:{column(text, 7, '[100, 250]')}: cameras[0].lines[0].points[1]: "
        "line 'door': end [100, 250] is outside the 320x240 frame"
    )
    assert PASSWORD not in out + err


@pytest.mark.rtsp
def test_probe_live_passes_a_config_inside_the_stream_frame(
    camera: RtspCamera, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    code, _, out, err = check(tmp_path, config_text(camera.url), capfd, "--probe-live", "--timeout", "10")
    assert code == 0, err
    port = camera.port
    assert f"lobby: rtsp rtsp://***@127.0.0.1:{port}/cam (live: 320x240 frame ok)" in out
    assert PASSWORD not in out + err


def test_probe_live_exits_2_for_an_rtsp_url_nobody_answers(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    port = dm.free_port()
    text = config_text(f"rtsp://admin:{PASSWORD}@127.0.0.1:{port}/stream1")
    code, path, out, err = check(tmp_path, text, capfd, "--probe-live", "--timeout", "3")
    assert code == 2 and "ok" not in out
    assert err.splitlines()[-1].startswith(
        f"occupancy config: error: {path}:3:13: cameras[0].source: rtsp://***@127.0.0.1:{port}/stream1: cannot open"
    )
    assert PASSWORD not in out + err and "admin" not in out + err


@pytest.mark.rtsp
def test_probe_live_gives_up_on_a_camera_that_never_answers(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    if not RtspCamera.available():
        pytest.skip(NO_CAMERA)
    with RtspCamera(dm.free_port(), user=USER, password=PASSWORD) as frozen:
        frozen.freeze()  # the port accepts connections, nothing answers
        try:
            code, path, out, err = check(
                tmp_path, config_text(frozen.url), capfd, "--probe-live", "--timeout", "2"
            )
        finally:
            frozen.thaw()
    assert code == 2 and "ok" not in out
    last = err.splitlines()[-1]
    assert last.startswith(f"occupancy config: error: {path}:3:13: cameras[0].source: rtsp://***@127.0.0.1:")
    assert last.endswith("2 s") and PASSWORD not in out + err
