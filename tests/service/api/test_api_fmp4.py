"""The fMP4 muxer's parts: Annex-B parsing, AVCC samples, avcC, and box layout."""

from __future__ import annotations

import struct

import pytest

from clients import wire
from service.api import fmp4

SPS = bytes.fromhex("6742c01e da02 80bf e5c0 4400 0003 0004 0000 0300 f03c 58ba 80".replace(" ", ""))
PPS = bytes.fromhex("68ce3c80")
IDR = bytes.fromhex("65888400ff")
AUD = bytes.fromhex("0910")


def test_api_split_annexb_handles_both_start_codes_and_trailing_zeros() -> None:
    stream = (
        b"\x00\x00\x00\x01"
        + AUD
        + b"\x00\x00\x01"
        + SPS
        + b"\x00\x00\x00\x01"
        + PPS
        + b"\x00\x00\x01"
        + IDR
        + b"\x00\x00"
    )
    assert wire.split_annexb(stream) == [AUD, SPS, PPS, IDR]
    assert wire.parameter_sets(stream) == (SPS, PPS)
    assert wire.parameter_sets(b"\x00\x00\x01" + IDR) == (None, None)


def test_api_avcc_sample_has_lengths_and_no_parameter_sets() -> None:
    stream = (
        b"\x00\x00\x00\x01"
        + AUD
        + b"\x00\x00\x00\x01"
        + SPS
        + b"\x00\x00\x00\x01"
        + PPS
        + b"\x00\x00\x00\x01"
        + IDR
    )
    assert fmp4.annexb_to_avcc(stream) == struct.pack(">I", len(IDR)) + IDR


def test_api_codec_string_and_avcc_record_come_from_the_sps() -> None:
    assert wire.codec_string(SPS) == "avc1.42c01e"
    record = fmp4.avcc_record(SPS, PPS)
    assert record[:6] == bytes((1, 0x42, 0xC0, 0x1E, 0xFF, 0xE1))
    assert record[6:8] == struct.pack(">H", len(SPS)) and record[8 : 8 + len(SPS)] == SPS
    with pytest.raises(ValueError):
        wire.codec_string(PPS)
    with pytest.raises(ValueError):
        fmp4.avcc_record(SPS, SPS)


def test_api_fragment_offsets_point_at_the_sample() -> None:
    sample = struct.pack(">I", len(IDR)) + IDR
    frag = fmp4.media_fragment(7, 123_456_789_000, 3000, sample, keyframe=True)
    moof_size = struct.unpack(">I", frag[:4])[0]
    assert frag[4:8] == b"moof" and frag[moof_size + 4 : moof_size + 8] == b"mdat"
    trun = frag.find(b"trun")
    data_offset = struct.unpack(">i", frag[trun + 12 : trun + 16])[0]
    assert frag[data_offset:] == sample  # default-base-is-moof: offset from the moof's first byte
    tfdt = frag.find(b"tfdt")
    assert frag[tfdt + 4] == 1  # version 1: a 64-bit decode time
    assert struct.unpack(">Q", frag[tfdt + 8 : tfdt + 16])[0] == 123_456_789_000
    assert struct.unpack(">III", frag[trun + 16 : trun + 28])[:2] == (3000, len(sample))
    mfhd = frag.find(b"mfhd")
    assert struct.unpack(">I", frag[mfhd + 8 : mfhd + 12])[0] == 7
    delta = fmp4.media_fragment(8, 0, 3000, sample, keyframe=False)
    assert struct.unpack(">I", delta[mfhd + 8 : mfhd + 12])[0] == 8


def _full_box_flags(data: bytes, kind: bytes) -> int:
    """The 24-bit ``flags`` of the first full box ``kind`` in ``data``."""
    at = data.find(kind)
    return struct.unpack(">I", data[at + 4 : at + 8])[0] & 0xFF_FFFF


def _sample_flags(fragment: bytes) -> dict[str, int]:
    """The one sample's ``sample_flags`` of a fragment's ``trun``, split into the fields of
    ISO/IEC 14496-12 8.8.3.1 (4 reserved bits, is_leading 2, sample_depends_on 2,
    sample_is_depended_on 2, sample_has_redundancy 2, sample_padding_value 3,
    sample_is_non_sync_sample 1, sample_degradation_priority 16)."""
    trun = fragment.find(b"trun")
    word = struct.unpack(">I", fragment[trun + 24 : trun + 28])[0]
    return {
        "reserved": word >> 28,
        "is_leading": (word >> 26) & 3,
        "depends_on": (word >> 24) & 3,
        "is_depended_on": (word >> 22) & 3,
        "has_redundancy": (word >> 20) & 3,
        "padding": (word >> 17) & 7,
        "non_sync": (word >> 16) & 1,
        "degradation_priority": word & 0xFFFF,
        "word": word,
    }


def test_api_fragment_flags_are_the_iso_bmff_values() -> None:
    """Box and sample flags against the values ISO/IEC 14496-12 defines (not the module's names)."""
    sample = struct.pack(">I", len(IDR)) + IDR
    key = fmp4.media_fragment(1, 0, 3000, sample, keyframe=True)
    delta = fmp4.media_fragment(2, 3000, 3000, sample, keyframe=False)
    # tfhd 8.8.7.1: 0x020000 default-base-is-moof, nothing else (no base offset, no defaults).
    assert _full_box_flags(key, b"tfhd") == 0x02_0000
    # trun 8.8.8.1: 0x000001 data-offset, 0x000100 duration, 0x000200 size, 0x000400 flags present.
    assert _full_box_flags(key, b"trun") == 0x0001 | 0x0100 | 0x0200 | 0x0400
    # A keyframe depends on no other sample (sample_depends_on 2) and is a sync sample.
    assert _sample_flags(key) == {
        "reserved": 0,
        "is_leading": 0,
        "depends_on": 2,
        "is_depended_on": 0,
        "has_redundancy": 0,
        "padding": 0,
        "non_sync": 0,
        "degradation_priority": 0,
        "word": 0x0200_0000,
    }
    # Any other frame depends on others (sample_depends_on 1) and is not a sync sample.
    assert _sample_flags(delta) == {
        "reserved": 0,
        "is_leading": 0,
        "depends_on": 1,
        "is_depended_on": 0,
        "has_redundancy": 0,
        "padding": 0,
        "non_sync": 1,
        "degradation_priority": 0,
        "word": 0x0101_0000,
    }


def test_api_init_segment_box_sizes_are_consistent() -> None:
    init = fmp4.init_segment(640, 480, SPS, PPS)

    def walk(data: bytes, containers: set[bytes], depth: int = 0) -> list[bytes]:
        names, offset = [], 0
        while offset < len(data):
            size, kind = struct.unpack(">I4s", data[offset : offset + 8])
            assert 8 <= size <= len(data) - offset
            names.append(kind)
            if kind in containers:
                names += walk(data[offset + 8 : offset + size], containers, depth + 1)
            offset += size
        assert offset == len(data)
        return names

    names = walk(init, {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"mvex", b"dinf"})
    for kind in (b"ftyp", b"moov", b"mvhd", b"tkhd", b"mdhd", b"hdlr", b"stsd", b"mvex", b"trex"):
        assert kind in names
    assert b"avcC" in init and init.find(SPS) > init.find(b"avcC")
