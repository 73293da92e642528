"""The video attachment and the history query's parameters (pure functions), and the buffers."""

from __future__ import annotations

import pytest

from clients.wire import VIDEO_ATTACHMENT, decode_video_attachment, encode_video_attachment
from service.publishers.buffers import DropOldest, LatestMailbox
from service.publishers.zenoh_wire import BadQuery, parse_history_request, parse_range_request
from service.types import VideoSample


def test_video_attachment_is_26_little_endian_bytes_and_round_trips() -> None:
    sample = VideoSample("cam0", b"", pts=0x0102030405, keyframe=True, timestamp=1.25, sequence=7)
    data = encode_video_attachment(sample)
    assert VIDEO_ATTACHMENT.size == len(data) == 26
    assert data[:2] == b"\x01\x01" and data[2:10] == bytes([5, 4, 3, 2, 1, 0, 0, 0])
    att = decode_video_attachment(data + b"future fields")
    assert (att.pts, att.keyframe, att.sequence, att.timestamp) == (0x0102030405, True, 7, 1.25)
    assert not decode_video_attachment(encode_video_attachment(VideoSample("c", b"", 1, False, 0.0))).keyframe
    with pytest.raises(ValueError, match="bytes"):
        decode_video_attachment(data[:10])
    with pytest.raises(ValueError, match="version"):
        decode_video_attachment(b"\x02" + data[1:])


def test_history_parameters_defaults_and_iso() -> None:
    req = parse_history_request({}, now=10_000.0)
    assert (req.since, req.until, req.step, req.limit) == (6400.0, 10_000.0, None, 1000)
    req = parse_history_request(
        {"since": "2026-01-01T12:00:00", "until": "2026-01-01T14:00:00+01:00", "step": "60", "_anyke": ""}
    )
    assert (req.since, req.until, req.step) == (1_767_268_800.0, 1_767_268_800.0 + 3600, 60.0)


@pytest.mark.parametrize(
    ("params", "word"),
    [
        ({"since": "noon"}, "since"),
        ({"until": "nan"}, "until"),
        ({"since": "20", "until": "10"}, "before"),
        ({"step": "0"}, "step"),
        ({"step": "x"}, "step"),
        ({"limit": "0"}, "limit"),
        ({"limit": "1.5"}, "limit"),
        ({"sinse": "1"}, "unknown"),
    ],
)
def test_history_parameters_rejected_with_a_reason(params: dict[str, str], word: str) -> None:
    with pytest.raises(BadQuery, match=word):
        parse_history_request(params, now=1000.0)


def test_range_parameters_of_zone_and_line_history_share_the_rules_but_take_no_step() -> None:
    req = parse_range_request({}, now=10_000.0)
    assert (req.since, req.until, req.limit) == (6400.0, 10_000.0, 1000)
    req = parse_range_request(
        {"since": "2026-01-01T12:00:00Z", "until": "1767272400", "limit": "5", "_anyke": ""}
    )
    assert (req.since, req.until, req.limit) == (1_767_268_800.0, 1_767_272_400.0, 5)
    for params, word in (
        ({"step": "60"}, "unknown"),
        ({"since": "noon"}, "since"),
        ({"since": "20", "until": "10"}, "before"),
        ({"limit": "10001"}, "limit"),
    ):
        with pytest.raises(BadQuery, match=word):
            parse_range_request(params, now=1000.0)


def test_buffers_are_bounded_and_count_what_they_drop() -> None:
    box: LatestMailbox[str, int] = LatestMailbox()
    for i in range(5):
        box.put("a", i)
    box.put("b", 9)
    assert box.take_all() == [("a", 4), ("b", 9)] and box.replaced == 4 and len(box) == 0
    fifo: DropOldest[int] = DropOldest(3)
    for i in range(10):
        fifo.put(i)
    assert fifo.take_all() == [7, 8, 9] and fifo.dropped == 7 and fifo.wake.is_set()
