"""A synthetic camera feeding a daemon hub the way the pipeline does: frames drawn, H.264 by PyAV
libx264 (like the pipeline's encoder), counts at a fixed rate. No detector, no source.

Lab code beside the benches, not in the wheel: ``occupancy bench api`` and the API tests share it.
"""

from __future__ import annotations

import fractions
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from service.hub import CameraHub, Hub
from service.types import (
    CameraInfo,
    CameraState,
    CameraStatus,
    CountSnapshot,
    Detection,
    VideoFormat,
    VideoSample,
)


@dataclass
class FeedStats:
    frames: int = 0
    detections: int = 0
    publish_s: list[float] = field(default_factory=list)
    """Seconds spent in each ``hub.video.publish`` call (what listeners cost the producer)."""
    started: float = 0.0
    stopped: float = 0.0

    @property
    def fps(self) -> float:
        span = (self.stopped or time.perf_counter()) - self.started
        return self.frames / span if span > 0 else 0.0

    @property
    def detect_hz(self) -> float:
        span = (self.stopped or time.perf_counter()) - self.started
        return self.detections / span if span > 0 else 0.0


class SyntheticFeed:
    """Feeds one camera of a hub the way the pipeline does, from a producer thread.

    Frames ``[height, width, 3]`` uint8 BGR with a moving box are encoded by libx264 (ultrafast,
    zerolatency, repeat headers: SPS/PPS before each keyframe, Annex-B) into ``VideoSample``s with
    90 kHz pts; every ``detect_every``-th frame gets a ``CountSnapshot``.
    """

    def __init__(
        self,
        camera: CameraHub,
        *,
        width: int = 320,
        height: int = 240,
        fps: float = 15.0,
        gop: int = 15,
        detect_every: int = 3,
        bitrate_kbps: int = 500,
        noise: bool = False,
    ) -> None:
        import av

        self.camera, self.width, self.height, self.fps, self.gop = camera, width, height, fps, gop
        self.detect_every = detect_every
        self.noise = noise
        self._rng = np.random.default_rng(0)
        codec = av.CodecContext.create("libx264", "w")
        codec.width, codec.height, codec.pix_fmt = width, height, "yuv420p"
        codec.time_base = fractions.Fraction(1, 90_000)
        codec.framerate = fractions.Fraction(round(fps * 1000), 1000)
        codec.bit_rate = bitrate_kbps * 1000
        codec.options = {
            "preset": "ultrafast",
            "tune": "zerolatency",
            "x264-params": f"repeat-headers=1:keyint={gop}:min-keyint={gop}:scenecut=0:threads=1",
        }
        self._codec = codec
        self.stats = FeedStats()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> SyntheticFeed:
        cid = self.camera.info.id
        self.camera.status.publish(CameraStatus(cid, CameraState.STREAMING, time.time()))
        self._thread = threading.Thread(target=self._run, name=f"feed-{cid}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        self.stats.stopped = time.perf_counter()

    def wait_frames(self, n: int, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while self.stats.frames < n:
            if time.monotonic() > deadline:
                raise TimeoutError(f"feed produced {self.stats.frames} of {n} frames")
            time.sleep(0.01)

    def frame(self, index: int) -> np.ndarray:
        if self.noise:  # incompressible: large access units, as from a busy high-bitrate scene
            img = self._rng.integers(0, 256, (self.height, self.width, 3), np.uint8)
        else:
            img = np.zeros((self.height, self.width, 3), np.uint8)
            img[:, :, 1] = 40
        x = (index * 4) % max(1, self.width - 40)
        img[self.height // 3 : self.height // 3 + 40, x : x + 40] = (255, 255, 255)
        img[-10:, : (index % self.width)] = (0, 0, 255)
        return img

    def _run(self) -> None:
        import av

        cam, stats = self.camera, self.stats
        period = 1.0 / self.fps
        pts_step = round(90_000 / self.fps)
        stats.started = time.perf_counter()
        next_at = stats.started
        index = 0
        sequence = 0
        while not self._stop.is_set():
            img = self.frame(index)
            cam.counters.frames_in += 1
            frame = av.VideoFrame.from_ndarray(img, format="bgr24").reformat(format="yuv420p")
            frame.pts = index * pts_step
            for packet in self._codec.encode(frame):
                data = bytes(packet)
                if cam.video_format is None and packet.is_keyframe:
                    self._set_format(data)
                sample = VideoSample(
                    cam.info.id, data, int(packet.pts or 0), bool(packet.is_keyframe), time.time(), sequence
                )
                sequence += 1
                t0 = time.perf_counter()
                cam.video.publish(sample)
                stats.publish_s.append(time.perf_counter() - t0)
                cam.counters.frames_encoded += 1
            cam.publish_frame(img, index)
            if index % self.detect_every == 0:
                people = 1 + (index // 30) % 4
                dets = tuple(
                    Detection((40.0 + 50 * k, 60.0, 30.0, 70.0, 15.0 * k), 0.9 - 0.05 * k)
                    for k in range(people)
                )
                cam.counts.publish(
                    CountSnapshot(
                        cam.info.id, people, float(people), time.time(), index, dets, latency_s=0.02
                    )
                )
                cam.counters.detections_run += 1
                cam.detect_rate.tick()
                stats.detections += 1
            stats.frames += 1
            cam.frame_rate.tick()
            index += 1
            next_at += period
            delay = next_at - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_at = time.perf_counter()  # behind: do not try to catch up in a burst

    def _set_format(self, keyframe: bytes) -> None:
        from clients import wire

        sps, pps = wire.parameter_sets(keyframe)
        assert sps is not None and pps is not None
        self.camera.video_format = VideoFormat(
            self.width, self.height, self.fps, sps, pps, wire.codec_string(sps)
        )


def synthetic_hub(cameras: int = 1, **feed: object) -> tuple[Hub, list[SyntheticFeed]]:
    """A hub of ``cam0..`` cameras, each with a (not yet started) :class:`SyntheticFeed`."""
    hub = Hub([CameraInfo(f"cam{i}", f"Camera {i}", f"synthetic://{i}") for i in range(cameras)])
    return hub, [SyntheticFeed(cam, **feed) for cam in hub.cameras()]  # type: ignore[arg-type]
