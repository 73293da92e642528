"""The H.264 encoder: decodable Annex-B, SPS/PPS before every keyframe, fixed GOP, 90 kHz pts."""

from __future__ import annotations

import av
import daemon_media as dm
import numpy as np
import pytest

from clients.wire import codec_string, split_annexb
from service.config.model import VideoConfig
from service.pipeline.encode import H264Encoder, output_size


def encode_clip(frames: int = 25, gop: int = 10) -> tuple[H264Encoder, list]:  # type: ignore[type-arg]
    encoder = H264Encoder("cam0", 320, 240, 15.0, VideoConfig(gop=gop, bitrate_kbps=500))
    samples = []
    for i in range(frames):
        samples += encoder.encode(dm.moving_frame(i, 320, 240), i * 6000)
    return encoder, samples


def test_one_access_unit_per_frame_with_headers_on_every_keyframe() -> None:
    _encoder, samples = encode_clip()
    assert len(samples) == 25  # zerolatency: nothing held back
    keys = [i for i, s in enumerate(samples) if s.keyframe]
    assert keys == [0, 10, 20]  # fixed GOP
    for s in samples:
        assert s.data.startswith((b"\x00\x00\x00\x01", b"\x00\x00\x01"))  # Annex-B
        kinds = [u[0] & 0x1F for u in split_annexb(s.data)]
        if s.keyframe:
            assert kinds.index(7) < kinds.index(8) < kinds.index(5)  # SPS, PPS, then the IDR slice
        else:
            assert 7 not in kinds and 5 not in kinds
    assert [s.pts for s in samples] == [i * 6000 for i in range(25)]
    assert [s.sequence for s in samples] == list(range(25))


def test_video_format_matches_the_stream() -> None:
    encoder, samples = encode_clip(5)
    fmt = encoder.video_format
    assert fmt is not None and (fmt.width, fmt.height) == (320, 240)
    assert fmt.sps[0] & 0x1F == 7 and fmt.pps[0] & 0x1F == 8
    assert fmt.codec == codec_string(fmt.sps) and fmt.codec.startswith("avc1.")
    assert len(fmt.codec) == len("avc1.42e01f")
    # The pts unit it reports is the one encode() takes (1/90000 s): frames fed 6000 apart, 1/15 s.
    assert [s.pts * fmt.time_base for s in samples] == pytest.approx([i / 15 for i in range(5)])
    # The stream itself declares the rate (H.264 VUI timing, read back by FFmpeg's decoder).
    decoder = av.CodecContext.create("h264", "r")
    for s in samples:
        decoder.decode(av.Packet(s.data))
    assert decoder.framerate == fmt.fps == 15


def test_a_consumer_joining_at_any_keyframe_decodes() -> None:
    _, samples = encode_clip()
    decoder = av.CodecContext.create("h264", "r")
    decoded = []
    for s in samples[10:]:  # join at the second keyframe without the first SPS/PPS
        decoded += decoder.decode(av.Packet(s.data))
    decoded += decoder.decode(None)
    assert len(decoded) == 15
    image = decoded[0].to_ndarray(format="bgr24")
    reference = dm.moving_frame(10, 320, 240).astype(np.int16)
    assert np.abs(image.astype(np.int16) - reference).mean() < 12  # the picture, not noise


def test_codec_string_from_sps_bytes() -> None:
    assert codec_string(bytes([0x67, 0x64, 0x00, 0x1F, 0xAC])) == "avc1.64001f"
    assert codec_string(bytes([0x67, 0x42, 0xE0, 0x1E])) == "avc1.42e01e"


def test_output_size_scales_down_only_and_is_even() -> None:
    assert output_size(2048, 2048, 1024) == (1024, 1024)
    assert output_size(1920, 1080, 1024) == (1024, 576)
    assert output_size(321, 241, 1024) == (320, 240)
