"""HLS (RFC 8216) of one camera: fMP4 segments cut at keyframes from the fragments the video WebSocket sends.

:class:`HlsSegmenter` is a :class:`~service.api.fanout.FragmentTap` of the camera's
:class:`~service.api.fanout.VideoFanout`: every moof+mdat fragment (one frame each) is appended to the
segment in progress; a keyframe at or after ``segment_s`` of collected media closes it. A segment is
therefore one or more whole GOPs, starts with an IDR frame (``EXT-X-INDEPENDENT-SEGMENTS``) and is
decodable after the init segment of its epoch (``EXT-X-MAP``; a new SPS/PPS, as after a resolution
change, starts a new epoch behind an ``EXT-X-DISCONTINUITY``).

Low-Latency HLS (``part_s`` > 0): the frames of a segment are also grouped into partial segments of at
most ``part_s`` seconds (``EXT-X-PART``, the first of a segment ``INDEPENDENT=YES``), listed for the
last segments and the one in progress, with an ``EXT-X-PRELOAD-HINT`` for the next part and blocking
playlist reloads (``EXT-X-SERVER-CONTROL:CAN-BLOCK-RELOAD=YES``, ``?_HLS_msn=&_HLS_part=``).
A segment's bytes are its parts' bytes joined once, when it closes.

Memory is bounded: the playlist lists the last ``playlist_segments`` segments, and two more are kept
for players that fetched the previous playlist; parts are kept only for the last
``PART_SEGMENTS`` segments; a segment in progress that outgrows ``MAX_SEGMENT_BYTES`` (no keyframe
for a long time) is dropped. Everything here runs on the API's event loop (the fanout delivers
there), so nothing is locked.

The segmenter is started by the first HLS request for a camera and stops, freeing its segments, when
no HLS request came for ``idle_stop_s`` (the next request starts it again).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from urllib.parse import quote

from service.api import fmp4
from service.api.fanout import InitSegment
from service.types import VideoSample

PLAYLIST_TYPE = "application/vnd.apple.mpegurl"
SEGMENT_TYPE = "video/iso.segment"
INIT_TYPE = "video/mp4"
MAX_SEGMENT_BYTES = 32 << 20
"""A segment in progress larger than this (no keyframe for a long time) is dropped."""
SPARE_SEGMENTS = 2
"""Segments kept beyond the playlist window, for players that fetched the previous playlist."""
PART_SEGMENTS = 3
"""Finished segments whose partial segments are listed (and kept), besides the one in progress."""


@dataclass(frozen=True, slots=True)
class Part:
    """One partial segment: whole frames, at most ``part_s`` long; ``independent``: starts at an IDR."""

    data: bytes
    duration: float
    independent: bool


@dataclass(frozen=True, slots=True)
class Segment:
    """One finished media segment.

    ``sequence`` is its media sequence number, ``epoch`` the init segment it needs, ``duration`` its
    length in seconds (from the 90 kHz decode times), ``discontinuity`` whether it does not follow
    the one before it (new init, a camera restart, dropped frames), ``discontinuity_sequence`` the
    discontinuities up to and including it, ``wallclock`` the encode time of its first frame,
    ``parts`` its partial segments (empty once it is older than ``PART_SEGMENTS`` or without LL-HLS).
    """

    sequence: int
    epoch: int
    data: bytes
    duration: float
    discontinuity: bool
    discontinuity_sequence: int
    wallclock: float
    frames: int
    parts: tuple[Part, ...] = ()


class HlsSegmenter:
    """The segments of one camera; fed on the event loop by the fanout, read by the HLS routes."""

    def __init__(
        self,
        segment_s: float,
        window: int,
        *,
        part_s: float = 0.0,
        on_idle: Callable[[], None] | None = None,
    ) -> None:
        self.segment_s, self.window, self.part_s = segment_s, window, part_s
        self._target_ticks = round(segment_s * fmp4.TIMESCALE)
        self._part_ticks = round(part_s * fmp4.TIMESCALE)
        self._segments: deque[Segment] = deque()
        self._inits: dict[int, bytes] = {}
        # the segment in progress: finished parts, and the frames of the part in progress
        self._parts: list[Part] = []
        self._frames_in_part: list[bytes] = []
        self._part_start_ticks = 0
        self._bytes = self._ticks = self._frames = 0
        self._epoch = -1
        self._last_epoch: int | None = None
        self._wallclock = 0.0
        self._end: int | None = None  # decode time the next sample should have
        self._broken = False  # the next segment does not follow the last one
        self._discontinuities = 0
        self._next_sequence = 0
        self._changed = asyncio.Event()
        self._on_idle = on_idle
        self.idle_stop_s: float | None = None
        self.last_request = time.monotonic()
        self.dropped_segments = 0
        """Segments given up: outgrew ``MAX_SEGMENT_BYTES`` or had frames dropped before the muxer."""

    @property
    def low_latency(self) -> bool:
        """Whether partial segments (LL-HLS) are cut."""
        return self._part_ticks > 0

    # -- the fanout's side (FragmentTap)
    def fragment(self, init: InitSegment, data: bytes, sample: VideoSample, duration: int) -> None:
        """Append one frame's moof+mdat; a keyframe past ``segment_s`` (or under a new init) cuts."""
        if self.idle_stop_s is not None and time.monotonic() - self.last_request > self.idle_stop_s:
            if self._on_idle is not None:
                self._on_idle()
            return
        started = bool(self._parts or self._frames_in_part)
        if sample.keyframe and started and (self._ticks >= self._target_ticks or init.epoch != self._epoch):
            self._close()
            started = False
        if not started:
            if not sample.keyframe:
                return  # a segment starts with an IDR frame
            self._epoch = init.epoch
            self._inits.setdefault(init.epoch, init.data)
            self._wallclock = sample.timestamp
            if self._end is not None and abs(sample.pts - self._end) > duration:
                self._broken = True  # a camera restart: the clock jumped
        self._frames_in_part.append(data)
        self._bytes += len(data)
        self._ticks += duration
        self._frames += 1
        self._end = sample.pts + duration
        if self._bytes > MAX_SEGMENT_BYTES:
            self.gap()
            return
        # a part ends where one more frame of this length would make it longer than part_s
        if self.low_latency and self._ticks - self._part_start_ticks + duration > self._part_ticks:
            self._close_part()

    def gap(self) -> None:
        """Frames were dropped: give up the segment in progress, start again at the next keyframe."""
        if self._parts or self._frames_in_part:
            self.dropped_segments += 1
        self._reset_parts()
        self._broken = True
        self._notify()

    def _reset_parts(self) -> None:
        self._parts, self._frames_in_part = [], []
        self._bytes = self._ticks = self._frames = self._part_start_ticks = 0

    def _close_part(self) -> None:
        if not self._frames_in_part:
            return
        self._parts.append(
            Part(
                data=b"".join(self._frames_in_part),
                duration=(self._ticks - self._part_start_ticks) / fmp4.TIMESCALE,
                independent=not self._parts,
            )
        )
        self._frames_in_part = []
        self._part_start_ticks = self._ticks
        self._notify()

    def _close(self) -> None:
        if self.low_latency:
            self._close_part()
        chunks = [p.data for p in self._parts] if self.low_latency else self._frames_in_part
        discontinuity = bool(self._next_sequence) and (self._broken or self._epoch != self._last_epoch)
        self._discontinuities += int(discontinuity)
        segment = Segment(
            sequence=self._next_sequence,
            epoch=self._epoch,
            data=b"".join(chunks),
            duration=self._ticks / fmp4.TIMESCALE,
            discontinuity=discontinuity,
            discontinuity_sequence=self._discontinuities,
            wallclock=self._wallclock,
            frames=self._frames,
            parts=tuple(self._parts),
        )
        self._next_sequence += 1
        self._last_epoch, self._broken = self._epoch, False
        self._reset_parts()
        self._segments.append(segment)
        while len(self._segments) > self.window + SPARE_SEGMENTS:
            self._segments.popleft()
        if len(self._segments) > PART_SEGMENTS and self._segments[-PART_SEGMENTS - 1].parts:
            old = self._segments[-PART_SEGMENTS - 1]  # no longer listed with parts: free them
            self._segments[-PART_SEGMENTS - 1] = dataclasses.replace(old, parts=())
        live = {s.epoch for s in self._segments} | {self._epoch}
        for epoch in [e for e in self._inits if e not in live]:
            del self._inits[epoch]
        self._notify()

    def _notify(self) -> None:
        self._changed.set()
        self._changed = asyncio.Event()

    # -- the routes' side
    def touch(self) -> None:
        """An HLS request came: keep cutting segments."""
        self.last_request = time.monotonic()

    @property
    def listed(self) -> list[Segment]:
        """The segments the playlist lists now (the last ``window``), oldest first."""
        return list(self._segments)[-self.window :]

    @property
    def target_duration(self) -> int:
        """``EXT-X-TARGETDURATION``: every listed ``EXTINF`` rounded to the nearest integer is at most
        this (RFC 8216 4.3.3.1); at least 1."""
        longest = max((s.duration for s in self.listed), default=self.segment_s)
        return max(1, math.floor(longest + 0.5))

    @property
    def next_sequence(self) -> int:
        """The media sequence number of the segment in progress."""
        return self._next_sequence

    def segment(self, sequence: int) -> Segment | None:
        """A kept segment by media sequence number; ``None`` when it is gone or not cut yet."""
        for seg in self._segments:
            if seg.sequence == sequence:
                return seg
        return None

    def part(self, sequence: int, index: int) -> Part | None:
        """Part ``index`` of segment ``sequence`` (finished or in progress); ``None`` if not there."""
        if sequence == self._next_sequence and (self._parts or self._frames_in_part):
            parts: tuple[Part, ...] | list[Part] = self._parts
        else:
            seg = self.segment(sequence)
            parts = seg.parts if seg is not None else ()
        return parts[index] if 0 <= index < len(parts) else None

    def init(self, epoch: int) -> bytes | None:
        """The init segment (ftyp+moov) of ``epoch``; ``None`` when no kept segment needs it."""
        return self._inits.get(epoch)

    def has(self, sequence: int, part: int | None = None) -> bool:
        """Whether the playlist now lists segment ``sequence`` (with ``part``: that part of it)."""
        if sequence < self._next_sequence:
            return True  # finished (with all its parts) or gone: nothing to wait for
        return part is not None and sequence == self._next_sequence and part < len(self._parts)

    async def wait_until(self, ready: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``ready()`` holds (checked at every new part or segment), ``timeout`` at most."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while not ready():
            left = deadline - loop.time()
            if left <= 0:
                return False
            try:
                async with asyncio.timeout(left):
                    await self._changed.wait()
            except TimeoutError:
                return ready()
        return True

    async def wait_for_segments(self, count: int, timeout: float) -> bool:
        """Wait until ``count`` segments are listed (at most ``timeout`` seconds); whether they are."""
        return await self.wait_until(lambda: len(self._segments) >= count, timeout)

    def playlist(self, token: str | None = None) -> str:
        """The media playlist (``#EXTM3U`` ...) of the listed segments; URIs carry ``?token=`` if given.

        Native players (Safari, TVs) cannot set headers, and resolve the segment URIs against the
        playlist's URL without its query, so the token a player passed in the query is passed on.
        """
        listed = self.listed
        query = f"?token={quote(token, safe='')}" if token else ""
        target = self.target_duration
        first = listed[0] if listed else None
        lines = [
            "#EXTM3U",
            "#EXT-X-VERSION:7",
            f"#EXT-X-TARGETDURATION:{target}",
        ]
        if self.low_latency:
            lines.append(f"#EXT-X-SERVER-CONTROL:CAN-BLOCK-RELOAD=YES,PART-HOLD-BACK={3 * self.part_s:.3f}")
            lines.append(f"#EXT-X-PART-INF:PART-TARGET={self.part_s:.3f}")
        lines += [
            f"#EXT-X-MEDIA-SEQUENCE:{first.sequence if first else 0}",
            f"#EXT-X-DISCONTINUITY-SEQUENCE:{first.discontinuity_sequence if first else 0}",
            "#EXT-X-INDEPENDENT-SEGMENTS",
        ]
        epoch = None
        for seg in listed:
            if seg is not first and seg.discontinuity:
                lines.append("#EXT-X-DISCONTINUITY")
            if seg.epoch != epoch:
                lines.append(f'#EXT-X-MAP:URI="init-{seg.epoch}.mp4{query}"')
                epoch = seg.epoch
            stamp = datetime.fromtimestamp(seg.wallclock, UTC).isoformat(timespec="milliseconds")
            lines.append(f"#EXT-X-PROGRAM-DATE-TIME:{stamp.replace('+00:00', 'Z')}")
            lines += self._part_lines(seg.sequence, seg.parts, query)
            lines.append(f"#EXTINF:{seg.duration:.5f},")
            lines.append(f"seg-{seg.sequence}.m4s{query}")
        if self.low_latency and listed:
            # the segment in progress: its parts so far (under a new init: after the tags), and the next
            if self._parts and self._epoch != listed[-1].epoch:
                lines.append("#EXT-X-DISCONTINUITY")
                lines.append(f'#EXT-X-MAP:URI="init-{self._epoch}.mp4{query}"')
            elif self._parts and self._broken:
                lines.append("#EXT-X-DISCONTINUITY")
            lines += self._part_lines(self._next_sequence, self._parts, query)
            lines.append(
                f'#EXT-X-PRELOAD-HINT:TYPE=PART,URI="part-{self._next_sequence}.{len(self._parts)}.m4s{query}"'
            )
        return "\n".join(lines) + "\n"

    @staticmethod
    def _part_lines(sequence: int, parts: tuple[Part, ...] | list[Part], query: str) -> list[str]:
        return [
            f'#EXT-X-PART:DURATION={p.duration:.5f},URI="part-{sequence}.{i}.m4s{query}"'
            + (",INDEPENDENT=YES" if p.independent else "")
            for i, p in enumerate(parts)
        ]
