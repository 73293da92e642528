"""The bytes both sides agree on: H.264 Annex-B access units and the Zenoh video attachment.

The daemon writes these formats and the clients read them, so they are defined once, here; the
service imports this module (and :mod:`clients.backoff`), nothing else of ``clients``. It imports
nothing but the standard library.

Annex-B (ITU-T H.264 Annex B): NAL units each after a start code ``00 00 01`` or ``00 00 00 01``.
:func:`split_annexb` returns the NAL units without start codes and without trailing zero bytes (a NAL
unit never ends in ``00``: those are ``trailing_zero_8bits`` or the first byte of a 4-byte start code).

Zenoh video attachment (``{prefix}/{camera}/video``): 26 bytes, little-endian, ``struct`` format
``"<BBqQd"``::

    offset  size  field
    0       1     version      (1)
    1       1     flags        bit 0: keyframe (SPS and PPS precede the slices); other bits 0
    2       8     pts          int64, units of VideoFormat.time_base (1/90000 s)
    10      8     sequence     uint64, the encoder's access-unit counter (a gap means a drop)
    18      8     timestamp    float64, wall-clock encode time, seconds since the epoch (UTC)

A reader must check ``version`` and ignore trailing bytes (a later version may append fields).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Protocol

NAL_IDR, NAL_SEI, NAL_SPS, NAL_PPS, NAL_AUD = 5, 6, 7, 8, 9
START_CODE = b"\x00\x00\x00\x01"
"""The 4-byte start code a writer puts before each NAL unit."""

VIDEO_ATTACHMENT = struct.Struct("<BBqQd")
VIDEO_ATTACHMENT_VERSION = 1
FLAG_KEYFRAME = 0x01


def split_annexb(data: bytes) -> list[bytes]:
    """NAL units of an Annex-B byte stream (start codes ``00 00 01`` / ``00 00 00 01`` removed)."""
    nals: list[bytes] = []
    start = data.find(b"\x00\x00\x01")
    while start >= 0:
        begin = start + 3
        end = data.find(b"\x00\x00\x01", begin)
        nal = data[begin:] if end < 0 else data[begin:end]
        nal = nal.rstrip(b"\x00")  # trailing_zero_8bits and the first byte of a 4-byte start code
        if nal:
            nals.append(nal)
        start = end
    return nals


def nal_type(nal: bytes) -> int:
    """``nal_unit_type`` of a NAL unit (header byte first)."""
    return nal[0] & 0x1F


def parameter_sets(data: bytes) -> tuple[bytes | None, bytes | None]:
    """``(sps, pps)``: the first of each in an Annex-B access unit (``None`` where it has none)."""
    sps = pps = None
    for nal in split_annexb(data):
        kind = nal_type(nal)
        if kind == NAL_SPS and sps is None:
            sps = nal
        elif kind == NAL_PPS and pps is None:
            pps = nal
    return sps, pps


def codec_string(sps: bytes) -> str:
    """RFC 6381 codec string from an SPS NAL: profile, constraint flags, level -> ``"avc1.64001f"``."""
    if len(sps) < 4 or nal_type(sps) != NAL_SPS:
        raise ValueError("not an H.264 SPS NAL unit")
    return f"avc1.{sps[1]:02x}{sps[2]:02x}{sps[3]:02x}"


class VideoTiming(Protocol):
    """What the attachment carries of a sample (the daemon's and the client's ``VideoSample`` alike)."""

    @property
    def pts(self) -> int: ...

    @property
    def keyframe(self) -> bool: ...

    @property
    def sequence(self) -> int: ...

    @property
    def timestamp(self) -> float: ...


@dataclass(frozen=True, slots=True)
class VideoAttachment:
    """The decoded attachment of one video sample."""

    pts: int
    keyframe: bool
    sequence: int
    timestamp: float
    version: int = VIDEO_ATTACHMENT_VERSION


def encode_video_attachment(sample: VideoTiming) -> bytes:
    """A sample's timing -> the 26-byte attachment described in the module docstring."""
    flags = FLAG_KEYFRAME if sample.keyframe else 0
    return VIDEO_ATTACHMENT.pack(
        VIDEO_ATTACHMENT_VERSION, flags, sample.pts, sample.sequence & 0xFFFF_FFFF_FFFF_FFFF, sample.timestamp
    )


def decode_video_attachment(data: bytes) -> VideoAttachment:
    """The inverse of :func:`encode_video_attachment`; ``ValueError`` if too short or a newer major."""
    if len(data) < VIDEO_ATTACHMENT.size:
        raise ValueError(f"video attachment has {len(data)} bytes, expected {VIDEO_ATTACHMENT.size}")
    version, flags, pts, sequence, timestamp = VIDEO_ATTACHMENT.unpack_from(data)
    if version != VIDEO_ATTACHMENT_VERSION:
        raise ValueError(f"video attachment version {version} is not supported")
    return VideoAttachment(pts, bool(flags & FLAG_KEYFRAME), sequence, timestamp, version)
