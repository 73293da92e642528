"""Save the annotated stream to an MP4 file without re-encoding.

- :class:`Fmp4Recorder`: the WebSocket's fragmented MP4 (init segment, then ``moof``+``mdat``
  fragments) written as it comes: the file is a playable fragmented MP4.
- :class:`AnnexBRecorder`: Zenoh's H.264 Annex-B access units muxed into MP4 with PyAV (stream copy,
  pts from each sample's attachment, 1/90000 s). Recording starts at the first keyframe; the size is
  read by decoding that one keyframe (nothing is re-encoded).
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Any

from clients.results import VideoSample
from clients.wire import START_CODE, parameter_sets

TIME_BASE = Fraction(1, 90000)


class Fmp4Recorder:
    """Write fMP4 segments to ``path``; a repeated identical init segment is skipped.

    ``write`` returns False (and writes nothing) when a *different* init segment arrives: the stream
    changed parameters and one file cannot hold both; the caller stops.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = path.open("wb")
        self._init: bytes | None = None
        self.fragments = 0
        self.bytes = 0

    @staticmethod
    def is_init(segment: bytes) -> bool:
        return segment[4:8] == b"ftyp"

    def write(self, segment: bytes) -> bool:
        if self.is_init(segment):
            if self._init is not None:
                return segment == self._init  # the same init again is skipped; another one stops
            self._init = segment
        elif self._init is None:
            return True  # no init segment yet: a fragment alone is useless
        else:
            self.fragments += 1
        self._file.write(segment)
        self.bytes += len(segment)
        return True

    def close(self) -> None:
        self._file.close()


class AnnexBRecorder:
    """Mux Zenoh video samples into an MP4 at ``path`` by stream copy.

    ``fps`` only fills the container's nominal rate; timing comes from the samples' pts. Samples
    before the first keyframe are skipped; a pts that does not increase is skipped too (counted in
    ``skipped``).
    """

    def __init__(self, path: Path, *, fps: float = 15.0) -> None:
        self.path = path
        self.fps = fps
        self._out: Any = None
        self._stream: Any = None
        self._last_pts: int | None = None
        self._first_pts = 0
        self.samples = 0
        self.skipped = 0
        self.bytes = 0

    def _open(self, sample: VideoSample) -> None:
        import av

        sps, pps = parameter_sets(sample.data)
        if sps is None or pps is None:
            raise ValueError("the keyframe carries no SPS/PPS: cannot start an MP4")
        decoder = av.CodecContext.create("h264", "r")
        frames = decoder.decode(av.Packet(sample.data))
        width, height = (frames[0].width, frames[0].height) if frames else (decoder.width, decoder.height)
        if not width or not height:
            raise ValueError("cannot read the frame size from the first keyframe")
        self._out = av.open(str(self.path), "w", format="mp4")
        stream = self._out.add_stream("h264", rate=Fraction(round(self.fps * 1000), 1000))
        stream.width, stream.height = width, height
        stream.time_base = TIME_BASE
        stream.codec_context.extradata = START_CODE + sps + START_CODE + pps
        self._stream = stream
        self._first_pts = sample.pts

    def write(self, sample: VideoSample) -> None:
        import av

        if self._out is None:
            if not sample.keyframe:
                self.skipped += 1
                return
            self._open(sample)
        if self._last_pts is not None and sample.pts <= self._last_pts:
            self.skipped += 1
            return
        packet = av.Packet(sample.data)
        packet.pts = packet.dts = sample.pts - self._first_pts
        packet.time_base = TIME_BASE
        packet.stream = self._stream
        packet.is_keyframe = sample.keyframe
        self._out.mux(packet)
        self._last_pts = sample.pts
        self.samples += 1
        self.bytes += len(sample.data)

    def close(self) -> None:
        if self._out is not None:
            self._out.close()
            self._out = None
