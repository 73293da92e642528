"""Fragments per frame: a reading video client gets one fragment for every sample the pipeline
publishes from its first keyframe on, none merged and none left out (counted, not timed)."""

from __future__ import annotations

import json
import struct
import threading

from api_support import Live
from websockets.sync.client import connect

from service.types import VideoSample


def decode_time(fragment: bytes) -> int:
    """The 90 kHz decode time in a fragment's ``tfdt`` (version 1: 64 bits)."""
    at = fragment.find(b"tfdt")
    assert at > 0 and fragment[at + 4] == 1
    return int(struct.unpack(">Q", fragment[at + 8 : at + 16])[0])


def test_a_reading_client_gets_one_fragment_per_published_frame(live: Live) -> None:
    cam = live.hub.get("cam0")
    assert cam is not None
    published: list[VideoSample] = []
    lock = threading.Lock()

    def record(sample: VideoSample) -> None:
        with lock:
            published.append(sample)

    unsubscribe = cam.video.subscribe(record)
    try:
        with connect(f"{live.ws_url}/api/v1/cameras/cam0/video", open_timeout=5) as ws:
            init = json.loads(ws.recv(timeout=5))
            assert init["type"] == "init" and isinstance(ws.recv(timeout=5), bytes)
            received = [decode_time(ws.recv(timeout=5)) for _ in range(45)]  # 3 GOPs of 15
    finally:
        unsubscribe()
    with lock:
        pts = [s.pts for s in published]
        keyframes = {s.pts for s in published if s.keyframe}
    assert received[0] in keyframes  # it started at a keyframe
    first = pts.index(received[0])
    assert received == pts[first : first + 45]  # then every frame, in order, one fragment each
    assert live.ctx.clients.skips["cam0"] == 0  # it never had to skip to a keyframe
