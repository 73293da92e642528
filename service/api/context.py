"""What the routes share: the collaborators passed to ``create_app`` and the live per-app state."""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import SecretStr

from service.api.fanout import EventsFanout, VideoFanout
from service.api.hls import HlsSegmenter
from service.api.metrics import ApiMetrics, ClientCounts
from service.api.mjpeg import JpegCache
from service.api.slots import ClientSlots
from service.config.model import HlsConfig, HttpConfig
from service.hub import CameraHub, Hub
from service.types import CameraId, CountingStatus, CountSnapshot, HistoryReader


@dataclass
class ApiContext:
    """One app's state; the asyncio parts are bound to the server's loop at startup."""

    hub: Hub
    history: HistoryReader | None
    config: HttpConfig
    token: SecretStr | None
    """The API token (never printed: ``repr`` shows ``**********``); ``None``: the API is open."""
    web_root: Path | None
    jpeg_quality: int = 80
    hls_config: HlsConfig = field(default_factory=HlsConfig)
    """HLS segment length and window; ``enabled`` false: the HLS routes answer 404."""
    video_queue_items: int = 90
    """Most fragments queued for one video client before it skips to the next keyframe."""
    video_queue_bytes: int = 4 << 20
    """Most bytes queued for one video client before it skips to the next keyframe."""
    clients: ClientCounts = field(default_factory=ClientCounts)
    slots: dict[str, ClientSlots] = field(init=False)
    """Admission per stream kind: ``video`` and ``mjpeg`` capped by ``max_video_clients`` each,
    ``events`` by ``max_event_clients``."""
    metrics: ApiMetrics = field(init=False)
    started: float = field(default_factory=time.time)
    loop: asyncio.AbstractEventLoop | None = None
    stopping: asyncio.Event | None = None
    count_bodies: dict[CameraId, tuple[CountSnapshot | None, bytes, CountingStatus | None]] = field(
        default_factory=dict
    )
    """``GET .../count`` bodies, serialised once per new snapshot."""
    _video: dict[CameraId, VideoFanout] = field(default_factory=dict)
    _events: dict[CameraId, EventsFanout] = field(default_factory=dict)
    _jpeg: dict[CameraId, JpegCache] = field(default_factory=dict)
    _hls: dict[CameraId, HlsSegmenter] = field(default_factory=dict)

    def __post_init__(self) -> None:
        config = self.config
        self.slots = {
            "video": ClientSlots("video", self.clients, lambda: config.max_video_clients),
            "events": ClientSlots("events", self.clients, lambda: config.max_event_clients),
            "mjpeg": ClientSlots("mjpeg", self.clients, lambda: config.max_video_clients),
        }
        self.metrics = ApiMetrics(self.hub, self.clients)

    # -- life cycle (on the server's loop)
    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.stopping = asyncio.Event()
        self.metrics.start()

    def unbind(self) -> None:
        self.metrics.stop()
        for fan in self._video.values():
            for client in list(fan.clients):
                fan.remove(client)
        for cid, segmenter in list(self._hls.items()):
            self._video[cid].remove_tap(segmenter)
        self._hls.clear()
        for efan in self._events.values():
            for eclient in list(efan.clients):
                efan.remove(eclient)

    def request_stop(self) -> None:
        """Any thread: tell every stream to close (WebSockets with 1012)."""
        loop, stopping = self.loop, self.stopping
        if loop is not None and stopping is not None and not loop.is_closed():
            loop.call_soon_threadsafe(stopping.set)

    # -- per camera, created on first use (event loop only)
    def video(self, cam: CameraHub) -> VideoFanout:
        fan = self._video.get(cam.info.id)
        if fan is None:
            assert self.loop is not None

            def on_skip(cid: str = cam.info.id) -> None:
                self.clients.skips[cid] += 1

            fan = self._video[cam.info.id] = VideoFanout(cam, self.loop, on_skip)
        return fan

    def events(self, cam: CameraHub) -> EventsFanout:
        fan = self._events.get(cam.info.id)
        if fan is None:
            assert self.loop is not None
            fan = self._events[cam.info.id] = EventsFanout(cam, self.loop)
        return fan

    def hls(self, cam: CameraHub) -> HlsSegmenter:
        """The camera's HLS segmenter, started by this call if it is not running (event loop only).

        It stops itself (and frees its segments) after ``hls.idle_stop_s`` without a call here.
        """
        segmenter = self._hls.get(cam.info.id)
        if segmenter is None:
            fan = self.video(cam)
            cfg = self.hls_config

            def stop(cid: CameraId = cam.info.id) -> None:
                gone = self._hls.pop(cid, None)
                if gone is not None:
                    fan.remove_tap(gone)

            segmenter = HlsSegmenter(cfg.segment_s, cfg.playlist_segments, part_s=cfg.part_s, on_idle=stop)
            segmenter.idle_stop_s = cfg.idle_stop_s
            self._hls[cam.info.id] = segmenter
            fan.add_tap(segmenter)
        segmenter.touch()
        return segmenter

    def jpeg(self, cam: CameraHub) -> JpegCache:
        cache = self._jpeg.get(cam.info.id)
        if cache is None:
            cache = self._jpeg[cam.info.id] = JpegCache(cam, self.jpeg_quality)
        return cache

    @property
    def video_clients(self) -> int:
        return self.clients.total("video")
