"""``occupancy watch`` without a daemon: argument checks through the real CLI, the three views,
and the recorders' building blocks."""

from __future__ import annotations

import io
import json
import re
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

from clients.record import AnnexBRecorder, Fmp4Recorder
from clients.results import CountEvent, StatusEvent, VideoSample
from clients.terminal import Board, JsonView, LineView, TtyView, format_row
from clients.wire import split_annexb
from service.cli import main


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--http", "ftp://x"], "--http"),
        (["--http", "http://127.0.0.1:99999"], "port"),
        (["--http", "http://a:1", "--zenoh", "tcp/127.0.0.1:7447"], "exclude"),
        (["--zenoh", "127.0.0.1:7447"], "--zenoh"),
        (["--duration", "-1"], "--duration"),
        (["--duration", "nan"], "--duration"),
        (["--camera", "bad id!"], "--camera"),
        (["--record", "out.avi"], ".mp4"),
        (["--record", "/no/such/folder/out.mp4"], "does not exist"),
        (["--record", "x.mp4", "--camera", "a", "--camera", "b"], "one camera"),
        (["--token", " "], "--token"),
        (["--prefix", "a/*"], "--prefix"),
        (["--duration", "soon"], "invalid float"),
        (["--bogus"], "unrecognized"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(
    argv: list[str],
    needle: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        raise SystemExit(main(["watch", *argv]))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err


def events() -> list[CountEvent | StatusEvent]:
    return [
        StatusEvent("cam0", "streaming", 1_700_000_000.0),
        CountEvent("cam0", 3, 3.0, 1_700_000_000.5, 10),
        CountEvent("lobby", 5, 4.5, 1_700_000_000.6, 11),
        StatusEvent("lobby", "stalled", 1_700_000_001.0),
    ]


def test_board_keeps_rows_in_order_and_sums_the_total() -> None:
    board = Board(["lobby"])
    for event in events():
        board.apply(event)
    assert list(board.rows) == ["lobby", "cam0"]
    assert board.total == 8
    assert board.rows["lobby"].state == "stalled" and board.rows["cam0"].count == 3


def test_tty_view_redraws_in_place() -> None:
    out = io.StringIO()
    view = TtyView(out, max_hz=1e12)  # no rate limit
    board = Board()
    for event in events():
        view.update(board, board.apply(event))
    view.finish(board)
    text = out.getvalue()
    # the first draw has one row + total; every later draw first moves up over what it drew
    assert text.startswith("\x1b[2Kcam0")
    assert "\x1b[2F" in text and "\x1b[3F" in text
    last = text.rsplit("F", 1)[-1]
    lines = [re.sub(r"\x1b\[2K", "", line) for line in last.splitlines()]
    assert len(lines) == 3 and lines[0].startswith("cam0") and lines[1].startswith("lobby")
    assert lines[2].split()[:2] == ["total", "8"]
    assert "stalled" in lines[1] and "4.5" in lines[1]


def test_tty_view_limits_its_redraw_rate() -> None:
    out = io.StringIO()
    view = TtyView(out, max_hz=0.001)
    board = Board()
    for event in events():
        view.update(board, board.apply(event))
    assert out.getvalue().count("total") == 1  # the first draw only; the rest wait for tick()
    view.finish(board)
    assert out.getvalue().count("total") == 2


def test_line_and_json_views_print_one_line_per_update() -> None:
    lines, docs = io.StringIO(), io.StringIO()
    board_a, board_b = Board(), Board()
    line_view, json_view = LineView(lines), JsonView(docs)
    for event in events():
        line_view.update(board_a, board_a.apply(event))
        json_view.update(board_b, board_b.apply(event))
    assert len(lines.getvalue().splitlines()) == 4
    assert "cam0 state=streaming count=3 smoothed=3.0 frame=10" in lines.getvalue()
    parsed = [json.loads(line) for line in docs.getvalue().splitlines()]
    assert parsed[1] == {
        "camera": "cam0",
        "state": "streaming",
        "count": 3,
        "smoothed": 3.0,
        "timestamp": "2023-11-14T22:13:20.500Z",
        "frame": 10,
    }
    assert "\x1b" not in lines.getvalue() + docs.getvalue()


def test_format_row_before_the_first_count() -> None:
    board = Board(["cam0"])
    assert format_row(board.rows["cam0"], 6).split() == [
        "cam0",
        "?",
        "-",
        "people",
        "(smoothed",
        "-)",
        "--:--:--",
    ]


def test_split_annexb_handles_3_and_4_byte_start_codes() -> None:
    data = b"\x00\x00\x00\x01\x67\xaa\x00\x00\x01\x68\xbb\x00\x00\x00\x01\x65\xcc\xdd"
    assert split_annexb(data) == [b"\x67\xaa", b"\x68\xbb", b"\x65\xcc\xdd"]


def encode_samples(n: int = 20, size: int = 64) -> list[VideoSample]:
    """Real H.264 Annex-B access units (libx264, SPS/PPS on keyframes), pts at 15 fps in 1/90000 s."""
    codec = av.CodecContext.create("libx264", "w")
    codec.width = codec.height = size
    codec.pix_fmt = "yuv420p"
    codec.time_base = Fraction(1, 90000)
    codec.options = {"preset": "ultrafast", "g": "5", "bf": "0", "repeat-headers": "1"}
    samples: list[VideoSample] = []
    for i in range(n):
        frame = av.VideoFrame.from_ndarray(np.full((size, size, 3), i * 10, dtype=np.uint8), format="rgb24")
        frame.pts = i * 6000
        for packet in codec.encode(frame):
            samples.append(
                VideoSample(
                    "cam0", bytes(packet), int(packet.pts or 0), packet.is_keyframe, len(samples), 0.0
                )
            )
    for packet in codec.encode(None):
        samples.append(
            VideoSample("cam0", bytes(packet), int(packet.pts or 0), packet.is_keyframe, len(samples), 0.0)
        )
    return samples


def test_annexb_recorder_stream_copies_from_the_first_keyframe(tmp_path: Path) -> None:
    samples = encode_samples()
    path = tmp_path / "copy.mp4"
    recorder = AnnexBRecorder(path)
    for sample in samples[2:]:  # joins mid-GOP: waits for the next keyframe
        recorder.write(sample)
    recorder.write(samples[-1])  # a repeated pts is skipped
    recorder.close()
    first_key = next(i for i, s in enumerate(samples) if i >= 2 and s.keyframe)
    assert recorder.samples == len(samples) - first_key
    with av.open(str(path)) as container:
        assert container.streams.video[0].codec_context.name == "h264"
        frames = list(container.decode(video=0))
    assert len(frames) == recorder.samples and frames[0].width == 64
    assert [round(float(f.time), 3) for f in frames[:3]] == [
        0.0,
        round(6000 / 90000, 3),
        round(12000 / 90000, 3),
    ]


def test_fmp4_recorder_skips_a_repeated_init_and_stops_on_a_new_one(tmp_path: Path) -> None:
    init = b"\x00\x00\x00\x10ftypisom\x00\x00\x00\x00"
    other = b"\x00\x00\x00\x10ftypiso6\x00\x00\x00\x00"
    moof = b"\x00\x00\x00\x08moof"
    recorder = Fmp4Recorder(tmp_path / "x.mp4")
    assert recorder.write(moof)  # before any init: dropped
    assert recorder.write(init) and recorder.write(moof) and recorder.write(init) and recorder.write(moof)
    assert not recorder.write(other)
    recorder.close()
    assert (tmp_path / "x.mp4").read_bytes() == init + moof + moof
    assert recorder.fragments == 2
