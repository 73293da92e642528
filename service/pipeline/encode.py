"""One libx264 encoder per camera: BGR frames in, Annex-B access units (SPS/PPS before each keyframe) out."""

from __future__ import annotations

import contextlib
import time
from fractions import Fraction

import numpy as np

from clients.wire import codec_string, parameter_sets
from service.config.model import VideoConfig
from service.types import CameraId, VideoFormat, VideoSample

PTS_HZ = 90_000
"""Presentation timestamps count 1/90000 s (the RTP/MPEG-TS video clock)."""


def output_size(width: int, height: int, max_side: int) -> tuple[int, int]:
    """Scale ``(width, height)`` down (never up) to fit ``max_side``; even sides (YUV 4:2:0)."""
    scale = min(1.0, max_side / max(width, height))
    w, h = max(2, int(width * scale) // 2 * 2), max(2, int(height * scale) // 2 * 2)
    return w, h


class H264Encoder:
    """libx264 (tune zerolatency, no B-frames, fixed GOP, ``repeat-headers``) for one camera.

    ``encode(image, pts)`` takes ``[H, W, 3]`` uint8 BGR of exactly ``(width, height)`` and returns the
    access units ready now (one per frame with zerolatency): Annex-B bytes, keyframes starting with
    SPS and PPS. ``video_format`` is set from the first keyframe's SPS/PPS.
    """

    def __init__(self, camera: CameraId, width: int, height: int, fps: float, config: VideoConfig) -> None:
        import av

        self.camera, self.width, self.height, self.fps = camera, width, height, fps
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height = width, height
        ctx.pix_fmt = "yuv420p"
        ctx.time_base = Fraction(1, PTS_HZ)
        ctx.framerate = Fraction(fps).limit_denominator(1001)
        ctx.bit_rate = config.bitrate_kbps * 1000
        ctx.gop_size = config.gop
        ctx.max_b_frames = 0
        kbps = config.bitrate_kbps
        ctx.options = {
            "preset": config.preset,
            "tune": "zerolatency",
            "x264-params": (
                f"keyint={config.gop}:min-keyint={config.gop}:scenecut=0:bframes=0:repeat-headers=1:"
                f"vbv-maxrate={kbps}:vbv-bufsize={kbps}:sliced-threads=0:threads=1"
            ),
        }
        ctx.open()
        self._ctx = ctx
        self._av = av
        self.video_format: VideoFormat | None = None
        self.sequence = 0
        self._last_pts = -1

    def encode(self, image: np.ndarray, pts: int) -> list[VideoSample]:
        """Encode one frame at ``pts`` (1/90000 s; forced to increase)."""
        pts = max(pts, self._last_pts + 1)
        self._last_pts = pts
        frame = self._av.VideoFrame.from_ndarray(image, format="bgr24").reformat(format="yuv420p")
        frame.pts = pts
        frame.time_base = self._ctx.time_base
        return self._wrap(self._ctx.encode(frame))

    def flush(self) -> list[VideoSample]:
        return self._wrap(self._ctx.encode(None))

    def _wrap(self, packets: list) -> list[VideoSample]:
        samples = []
        now = time.time()
        for packet in packets:
            data = bytes(packet)
            key = bool(packet.is_keyframe)
            if key and self.video_format is None:
                self.video_format = self._format_from(data)
            samples.append(
                VideoSample(
                    camera=self.camera,
                    data=data,
                    pts=int(packet.pts if packet.pts is not None else self._last_pts),
                    keyframe=key,
                    timestamp=now,
                    sequence=self.sequence,
                )
            )
            self.sequence += 1
        return samples

    def _format_from(self, data: bytes) -> VideoFormat:
        sps, pps = parameter_sets(data)
        if not sps or not pps:
            raise RuntimeError("x264 keyframe without SPS/PPS (repeat-headers not honoured)")
        return VideoFormat(
            width=self.width,
            height=self.height,
            fps=self.fps,
            sps=sps,
            pps=pps,
            codec=codec_string(sps),
            time_base=float(self._ctx.time_base),  # the unit of every sample's pts, as encoded
        )

    def close(self) -> None:
        with contextlib.suppress(Exception):  # a broken encoder has nothing left to give
            self.flush()
