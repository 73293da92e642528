"""Fragmented MP4 (ISO BMFF) for Media Source Extensions, from H.264 Annex-B access units.

One video track (id 1, timescale 90 kHz: the pts unit of :class:`service.types.VideoSample`).

- :func:`init_segment` -> ``ftyp`` + ``moov`` (``mvhd``, ``trak`` with an ``avc1``/``avcC`` sample entry
  built from the SPS/PPS, ``mvex``/``trex``).
- :func:`media_fragment` -> ``moof`` (``mfhd``, ``traf``: ``tfhd`` default-base-is-moof, ``tfdt``
  version 1 with the decode time, ``trun`` with one sample's duration, size, flags) + ``mdat``.

Samples carry AVCC NAL units (4-byte big-endian lengths) without SPS, PPS or access unit delimiters.
The encoder is assumed not to reorder frames (x264 ``tune=zerolatency``: no B-frames), so decode time
equals presentation time and ``trun`` has no composition offsets.
"""

from __future__ import annotations

import struct

from clients.wire import NAL_AUD, NAL_PPS, NAL_SPS, nal_type, split_annexb

TIMESCALE = 90_000
TRACK_ID = 1

_PARAMETER_NALS = frozenset((NAL_SPS, NAL_PPS, NAL_AUD))

# ISO/IEC 14496-12 8.8.3.1 sample flags: keyframes depend on nothing; the rest depend on others and
# are not sync samples.
SYNC_SAMPLE_FLAGS = 0x0200_0000
NON_SYNC_SAMPLE_FLAGS = 0x0101_0000

_MATRIX = struct.pack(">9I", 0x0001_0000, 0, 0, 0, 0x0001_0000, 0, 0, 0, 0x4000_0000)


def _box(kind: bytes, *payload: bytes) -> bytes:
    body = b"".join(payload)
    return struct.pack(">I", 8 + len(body)) + kind + body


def _full_box(kind: bytes, version: int, flags: int, *payload: bytes) -> bytes:
    return _box(kind, struct.pack(">I", (version << 24) | flags), *payload)


def annexb_to_avcc(data: bytes) -> bytes:
    """An Annex-B access unit as length-prefixed NALs, without SPS, PPS and delimiters."""
    parts: list[bytes] = []
    for nal in split_annexb(data):
        if nal_type(nal) in _PARAMETER_NALS:
            continue
        parts.append(struct.pack(">I", len(nal)))
        parts.append(nal)
    return b"".join(parts)


def avcc_record(sps: bytes, pps: bytes) -> bytes:
    """``AVCDecoderConfigurationRecord`` (ISO/IEC 14496-15 5.3.3.1) with one SPS and one PPS."""
    if len(sps) < 4 or nal_type(sps) != NAL_SPS:
        raise ValueError("not an H.264 SPS NAL unit")
    if not pps or nal_type(pps) != NAL_PPS:
        raise ValueError("not an H.264 PPS NAL unit")
    return (
        bytes(
            (1, sps[1], sps[2], sps[3], 0xFF, 0xE1)
        )  # version, profile, compat, level, 4-byte lengths, 1 SPS
        + struct.pack(">H", len(sps))
        + sps
        + b"\x01"
        + struct.pack(">H", len(pps))
        + pps
    )


def init_segment(width: int, height: int, sps: bytes, pps: bytes) -> bytes:
    """``ftyp`` + ``moov`` for one H.264 track of ``width`` x ``height`` pixels."""
    ftyp = _box(b"ftyp", b"isom", struct.pack(">I", 0x200), b"isom", b"iso6", b"avc1", b"mp41")
    mvhd = _full_box(
        b"mvhd",
        0,
        0,
        struct.pack(">IIII", 0, 0, 1000, 0),  # creation, modification, timescale, duration
        struct.pack(">IH", 0x0001_0000, 0x0100),  # rate 1.0, volume 1.0
        bytes(10),
        _MATRIX,
        bytes(24),
        struct.pack(">I", TRACK_ID + 1),  # next_track_ID
    )
    tkhd = _full_box(
        b"tkhd",
        0,
        0x3,  # enabled, in movie
        struct.pack(">IIIII", 0, 0, TRACK_ID, 0, 0),
        bytes(8),
        struct.pack(">hhhH", 0, 0, 0, 0),  # layer, alternate group, volume, reserved
        _MATRIX,
        struct.pack(">II", width << 16, height << 16),
    )
    mdhd = _full_box(b"mdhd", 0, 0, struct.pack(">IIIIHH", 0, 0, TIMESCALE, 0, 0x55C4, 0))  # 'und'
    hdlr = _full_box(b"hdlr", 0, 0, struct.pack(">I", 0), b"vide", bytes(12), b"VideoHandler\x00")
    vmhd = _full_box(b"vmhd", 0, 1, bytes(8))
    dinf = _box(b"dinf", _full_box(b"dref", 0, 0, struct.pack(">I", 1), _full_box(b"url ", 0, 1)))
    avc1 = _box(
        b"avc1",
        bytes(6),
        struct.pack(">H", 1),  # data_reference_index
        bytes(16),
        struct.pack(">HH", width, height),
        struct.pack(">II", 0x0048_0000, 0x0048_0000),  # 72 dpi
        bytes(4),
        struct.pack(">H", 1),  # frame_count
        bytes(32),  # compressorname
        struct.pack(">Hh", 0x0018, -1),  # depth, pre_defined
        _box(b"avcC", avcc_record(sps, pps)),
    )
    stbl = _box(
        b"stbl",
        _full_box(b"stsd", 0, 0, struct.pack(">I", 1), avc1),
        _full_box(b"stts", 0, 0, struct.pack(">I", 0)),
        _full_box(b"stsc", 0, 0, struct.pack(">I", 0)),
        _full_box(b"stsz", 0, 0, struct.pack(">II", 0, 0)),
        _full_box(b"stco", 0, 0, struct.pack(">I", 0)),
    )
    trak = _box(b"trak", tkhd, _box(b"mdia", mdhd, hdlr, _box(b"minf", vmhd, dinf, stbl)))
    trex = _full_box(b"trex", 0, 0, struct.pack(">IIIII", TRACK_ID, 1, 0, 0, 0))
    return ftyp + _box(b"moov", mvhd, trak, _box(b"mvex", trex))


def media_fragment(sequence: int, decode_time: int, duration: int, sample: bytes, keyframe: bool) -> bytes:
    """``moof`` + ``mdat`` carrying one AVCC sample.

    ``sequence`` is the fragment number (from 1), ``decode_time`` and ``duration`` are 90 kHz ticks.
    """
    flags = SYNC_SAMPLE_FLAGS if keyframe else NON_SYNC_SAMPLE_FLAGS
    mfhd = _full_box(b"mfhd", 0, 0, struct.pack(">I", sequence & 0xFFFF_FFFF))
    tfhd = _full_box(b"tfhd", 0, 0x02_0000, struct.pack(">I", TRACK_ID))  # default-base-is-moof
    tfdt = _full_box(b"tfdt", 1, 0, struct.pack(">Q", max(decode_time, 0)))
    # trun: data-offset, sample-duration, sample-size, sample-flags present; the data offset is
    # patched once the moof's size is known.
    trun_head = struct.pack(">I", 1)
    trun_tail = struct.pack(">III", max(duration, 0), len(sample), flags)
    trun_size = 8 + 4 + len(trun_head) + 4 + len(trun_tail)
    moof_size = 8 + len(mfhd) + 8 + len(tfhd) + len(tfdt) + trun_size
    trun = _full_box(b"trun", 0, 0x0701, trun_head, struct.pack(">i", moof_size + 8), trun_tail)
    moof = _box(b"moof", mfhd, _box(b"traf", tfhd, tfdt, trun))
    return moof + struct.pack(">I", 8 + len(sample)) + b"mdat" + sample
