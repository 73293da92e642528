"""Fan-out of a camera's live topics to WebSocket clients, each with a bounded send buffer.

One :class:`VideoFanout` / :class:`EventsFanout` per camera subscribes to the hub while it has
clients (none: no cost to the pipeline). Each item is turned into bytes once (an fMP4 fragment, a JSON
text) and offered to every client's :class:`SendQueue`. A client whose queue is full is not waited
for: video clients drop what is queued and resume at the next keyframe; event clients drop their
oldest message.
"""

from __future__ import annotations

import asyncio
import json
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from clients import wire
from service.api import fmp4
from service.api.inbox import LoopInbox
from service.hub import CameraHub, Unsubscribe
from service.types import SCHEMA_VERSION, CameraStatus, CountSnapshot, VideoFormat, VideoSample, iso_utc

Message = str | bytes


class SendQueue:
    """Messages waiting to go to one client, bounded in count and bytes."""

    def __init__(self, max_items: int, max_bytes: int) -> None:
        self.max_items, self.max_bytes = max_items, max_bytes
        self._items: deque[tuple[Message, object]] = deque()
        self._bytes = 0
        self._ready = asyncio.Event()

    def __len__(self) -> int:
        return len(self._items)

    @property
    def nbytes(self) -> int:
        return self._bytes

    def fits(self, size: int) -> bool:
        return len(self._items) < self.max_items and self._bytes + size <= self.max_bytes

    def put(self, message: Message, tag: object = None) -> None:
        self._items.append((message, tag))
        self._bytes += len(message)
        self._ready.set()

    def pop_oldest(self) -> None:
        message, _ = self._items.popleft()
        self._bytes -= len(message)

    def clear(self) -> None:
        self._items.clear()
        self._bytes = 0

    async def get(self) -> tuple[Message, object]:
        while not self._items:
            self._ready.clear()
            await self._ready.wait()
        message, tag = self._items.popleft()
        self._bytes -= len(message)
        return message, tag


# ----------------------------------------------------------------------------------------- video


@dataclass(frozen=True, slots=True)
class InitSegment:
    """The ``init`` text message and the binary ftyp+moov for one SPS/PPS pair; ``epoch`` counts changes."""

    epoch: int
    text: str
    data: bytes
    sps: bytes
    pps: bytes


def make_init(epoch: int, camera: str, fmt: VideoFormat, sps: bytes, pps: bytes) -> InitSegment:
    codec = wire.codec_string(sps)
    text = json.dumps(
        {
            "type": "init",
            "v": 1,
            "camera": camera,
            "codec": codec,
            "mime": f'video/mp4; codecs="{codec}"',
            "width": fmt.width,
            "height": fmt.height,
            "fps": fmt.fps,
            "timescale": fmp4.TIMESCALE,
        }
    )
    return InitSegment(epoch, text, fmp4.init_segment(fmt.width, fmt.height, sps, pps), sps, pps)


class VideoClient:
    """One video WebSocket: starts at a keyframe, skips to the next keyframe when it falls behind."""

    def __init__(self, max_items: int, max_bytes: int) -> None:
        self.queue = SendQueue(max_items, max_bytes)
        self.waiting_for_keyframe = True
        self.init_sent = -1  # epoch of the init segment this client has received
        self.init_queued = -1
        self.skips = 0
        self.fragments_sent = 0

    def offer(self, init: InitSegment, fragment: bytes, keyframe: bool) -> bool:
        """Queue one fragment; returns False (and skips to the next keyframe) when the queue is full."""
        if self.waiting_for_keyframe and not keyframe:
            return True
        needs_init = init.epoch not in (self.init_sent, self.init_queued)
        size = len(fragment) + (len(init.text) + len(init.data) if needs_init else 0)
        if not self.queue.fits(size):
            self.queue.clear()
            self.init_queued = -1
            self.waiting_for_keyframe = True
            self.skips += 1
            return False
        if needs_init:
            self.queue.put(init.text, ("init", init.epoch))
            self.queue.put(init.data, ("init", init.epoch))
            self.init_queued = init.epoch
        self.queue.put(fragment, None)
        self.waiting_for_keyframe = False
        return True

    def sent(self, tag: object) -> None:
        """Called after a message went out."""
        if isinstance(tag, tuple):
            self.init_sent = tag[1]
        else:
            self.fragments_sent += 1


class FragmentTap(Protocol):
    """Something besides the WebSocket clients that takes every fragment (the HLS segmenter)."""

    def fragment(self, init: InitSegment, data: bytes, sample: VideoSample, duration: int) -> None:
        """One moof+mdat ``data`` of ``sample``, lasting ``duration`` 90 kHz ticks, under ``init``."""

    def gap(self) -> None:
        """Samples were dropped before they were muxed: what was collected is no longer contiguous."""


class VideoFanout:
    """One camera's H.264 samples as fMP4 fragments, muxed once and offered to every client.

    ``taps`` (:class:`FragmentTap`, the HLS segmenter) get the same fragments; the hub subscription
    stays while there is a client or a tap.
    """

    def __init__(
        self, camera: CameraHub, loop: asyncio.AbstractEventLoop, on_skip: Callable[[], None]
    ) -> None:
        self.camera = camera
        self._loop = loop
        self._on_skip = on_skip
        self.clients: set[VideoClient] = set()
        self.taps: set[FragmentTap] = set()
        self._unsubscribe: Unsubscribe | None = None
        self._inbox: LoopInbox[VideoSample] = LoopInbox(loop, self._on_samples, maxlen=64)
        self.init: InitSegment | None = None
        self._epoch = 0
        self._sequence = 0
        self._last_pts: int | None = None

    def add(self, client: VideoClient) -> None:
        if self.init is None and (fmt := self.camera.video_format) is not None and fmt.sps and fmt.pps:
            self.init = make_init(self._epoch, self.camera.info.id, fmt, fmt.sps, fmt.pps)
        if self.init is not None:
            # The codec string and init segment go out at once; fragments start at the next keyframe.
            client.queue.put(self.init.text, ("init", self.init.epoch))
            client.queue.put(self.init.data, ("init", self.init.epoch))
            client.init_queued = self.init.epoch
        self.clients.add(client)
        if self._unsubscribe is None:
            self._unsubscribe = self.camera.video.subscribe(self._inbox.put)

    def add_tap(self, tap: FragmentTap) -> None:
        """Give ``tap`` every fragment from now on (it starts at a keyframe itself)."""
        self.taps.add(tap)
        if self._unsubscribe is None:
            self._unsubscribe = self.camera.video.subscribe(self._inbox.put)

    def remove_tap(self, tap: FragmentTap) -> None:
        self.taps.discard(tap)
        self._release()

    def remove(self, client: VideoClient) -> None:
        self.clients.discard(client)
        self._release()

    def _release(self) -> None:
        if not self.clients and not self.taps and self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
            self._last_pts = None

    def _on_samples(self, samples: list[VideoSample], dropped: int) -> None:
        if dropped:  # the loop fell behind the pipeline: every client resumes at a keyframe
            for client in self.clients:
                client.waiting_for_keyframe = True
            for tap in self.taps:
                tap.gap()
        for sample in samples:
            self._mux(sample)

    def _mux(self, sample: VideoSample) -> None:
        fmt = self.camera.video_format
        if sample.keyframe and fmt is not None:
            sps, pps = wire.parameter_sets(sample.data)
            sps, pps = sps or fmt.sps, pps or fmt.pps
            if sps and pps and (self.init is None or (sps, pps) != (self.init.sps, self.init.pps)):
                self._epoch += 1
                self.init = make_init(self._epoch, self.camera.info.id, fmt, sps, pps)
        if self.init is None:
            return  # nothing decodable before the first keyframe with parameter sets
        fps = fmt.fps if fmt is not None and fmt.fps > 0 else 15.0
        duration = round(fmp4.TIMESCALE / fps)
        if self._last_pts is not None and 0 < sample.pts - self._last_pts < 10 * fmp4.TIMESCALE:
            duration = sample.pts - self._last_pts
        self._last_pts = sample.pts
        self._sequence += 1
        fragment = fmp4.media_fragment(
            self._sequence, sample.pts, duration, fmp4.annexb_to_avcc(sample.data), sample.keyframe
        )
        for client in self.clients:
            if not client.offer(self.init, fragment, sample.keyframe):
                self._on_skip()
        for tap in tuple(self.taps):  # a tap may remove itself (the HLS segmenter when idle)
            tap.fragment(self.init, fragment, sample, duration)


# ---------------------------------------------------------------------------------------- events


class EventsClient:
    """One events WebSocket: JSON texts, the oldest dropped when the client falls behind."""

    def __init__(self, detections: bool, max_items: int = 64, max_bytes: int = 1 << 20) -> None:
        self.detections = detections
        self.queue = SendQueue(max_items, max_bytes)
        self.dropped = 0

    def offer(self, text: str) -> None:
        while len(self.queue) and not self.queue.fits(len(text)):
            self.queue.pop_oldest()
            self.dropped += 1
        self.queue.put(text)


def count_message(snap: CountSnapshot, detections: bool) -> str:
    doc = {"type": "count", **snap.count_json(), "latency_ms": round(snap.latency_s * 1000, 1)}
    if detections:
        doc["detections"] = [d.to_json() for d in snap.detections]
    return json.dumps(doc)


def figures_messages(snap: CountSnapshot) -> list[str]:
    """The ``zones`` and ``lines`` messages of a pass (the documents of ``GET .../zones`` and
    ``.../lines`` with a ``type``); none for a camera without zones or lines."""
    head = {
        "v": SCHEMA_VERSION,
        "camera": snap.camera,
        "timestamp": iso_utc(snap.timestamp),
        "frame": snap.frame,
    }
    texts = []
    if snap.zones:
        texts.append(json.dumps({"type": "zones", **head, "zones": [z.to_json() for z in snap.zones]}))
    if snap.lines:
        texts.append(json.dumps({"type": "lines", **head, "lines": [line.to_json() for line in snap.lines]}))
    return texts


def status_message(status: CameraStatus) -> str:
    return json.dumps({"type": "status", **status.to_json()})


class EventsFanout:
    """One camera's counts and status changes as JSON texts, serialised once per variant."""

    def __init__(self, camera: CameraHub, loop: asyncio.AbstractEventLoop) -> None:
        self.camera = camera
        self.clients: set[EventsClient] = set()
        self._unsubscribe: list[Unsubscribe] = []
        self._inbox: LoopInbox[CountSnapshot | CameraStatus] = LoopInbox(loop, self._on_items, maxlen=256)

    def add(self, client: EventsClient) -> None:
        # The current state first, so that a new client has something to show at once.
        if (status := self.camera.status.latest) is not None:
            client.offer(status_message(status))
        if (snap := self.camera.counts.latest) is not None:
            client.offer(count_message(snap, client.detections))
            for text in figures_messages(snap):
                client.offer(text)
        self.clients.add(client)
        if not self._unsubscribe:
            self._unsubscribe = [
                self.camera.counts.subscribe(self._inbox.put),
                self.camera.status.subscribe(self._inbox.put),
            ]

    def remove(self, client: EventsClient) -> None:
        self.clients.discard(client)
        if not self.clients:
            for unsubscribe in self._unsubscribe:
                unsubscribe()
            self._unsubscribe = []

    def _on_items(self, items: list[CountSnapshot | CameraStatus], dropped: int) -> None:
        for item in items:
            if isinstance(item, CameraStatus):
                text = status_message(item)
                for client in self.clients:
                    client.offer(text)
                continue
            full = lite = None
            for client in self.clients:
                if client.detections:
                    full = full or count_message(item, True)
                    client.offer(full)
                else:
                    lite = lite or count_message(item, False)
                    client.offer(lite)
            for text in figures_messages(item):
                for client in self.clients:
                    client.offer(text)
