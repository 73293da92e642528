"""The fMP4 video WebSocket and the events WebSocket on a live server."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from pathlib import Path

import av
import pytest
from api_support import HEIGHT, WIDTH, Live, raw_ws_handshake
from polling import wait_until
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from service.api.fanout import VideoClient

MAX_MESSAGES = 10_000
"""Messages the reading client may take to see 60 fragments while 60 are published."""


def boxes(data: bytes) -> list[bytes]:
    kinds, offset = [], 0
    while offset < len(data):
        size = struct.unpack(">I", data[offset : offset + 4])[0]
        kinds.append(data[offset + 4 : offset + 8])
        offset += size
    return kinds


def is_keyframe_fragment(data: bytes) -> bool:
    trun = data.find(b"trun")
    flags = struct.unpack(">I", data[trun + 24 : trun + 28])[0]  # after count, offset, duration, size
    return flags == 0x0200_0000


def receive_video(live: Live, fragments: int) -> tuple[dict, bytes, list[bytes]]:
    with connect(f"{live.ws_url}/api/v1/cameras/cam0/video", open_timeout=5) as ws:
        init = json.loads(ws.recv(timeout=5))
        init_segment = ws.recv(timeout=5)
        frags = [ws.recv(timeout=5) for _ in range(fragments)]
    assert isinstance(init_segment, bytes) and all(isinstance(f, bytes) for f in frags)
    return init, init_segment, frags  # type: ignore[return-value]


def test_api_video_ws_decodes_into_frames_of_the_configured_size(live: Live, tmp_path: Path) -> None:
    init, init_segment, frags = receive_video(live, 20)
    assert init["type"] == "init" and init["width"] == WIDTH and init["height"] == HEIGHT
    assert init["codec"] == live.hub.get("cam0").video_format.codec  # type: ignore[union-attr]
    assert init["mime"] == f'video/mp4; codecs="{init["codec"]}"'
    assert boxes(init_segment) == [b"ftyp", b"moov"]
    assert all(boxes(f) == [b"moof", b"mdat"] for f in frags)
    path = tmp_path / "received.mp4"
    path.write_bytes(init_segment + b"".join(frags))
    with av.open(str(path)) as container:
        frames = list(container.decode(video=0))
    assert len(frames) == 20
    assert {(f.width, f.height) for f in frames} == {(WIDTH, HEIGHT)}
    pts = [f.pts for f in frames]
    assert pts == sorted(pts) and len(set(pts)) == 20


def test_api_video_late_joiner_starts_at_a_keyframe(live: Live) -> None:
    live.feed.wait_frames(20)  # join mid-GOP, long after the first keyframe
    for _ in range(2):
        _, _, frags = receive_video(live, 16)
        assert is_keyframe_fragment(frags[0])
        keys = [is_keyframe_fragment(f) for f in frags]
        assert keys.count(True) >= 1 and keys[1:15].count(True) <= 1  # GOP of 15


def test_api_video_client_cap_closes_with_1013(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(max_video_clients=1)
    with connect(f"{live.ws_url}/api/v1/cameras/cam0/video") as first:
        first.recv(timeout=5)
        with connect(f"{live.ws_url}/api/v1/cameras/cam0/video") as second, pytest.raises(ConnectionClosed):
            second.recv(timeout=5)
        assert second.close_code == 1013 and "too many video clients" in (second.close_reason or "")
        assert isinstance(first.recv(timeout=5), bytes)  # the admitted client is unaffected


def test_api_video_unknown_camera_closes_with_4404(live: Live) -> None:
    with connect(f"{live.ws_url}/api/v1/cameras/nope/video") as ws, pytest.raises(ConnectionClosed):
        ws.recv(timeout=5)
    assert ws.close_code == 4404


def _video_clients(live: Live) -> list[VideoClient]:
    """The video clients of cam0, read on the server's event loop (where they change)."""

    async def snapshot() -> list[VideoClient]:
        return list(live.ctx.video(live.hub.get("cam0")).clients)  # type: ignore[arg-type]

    assert live.ctx.loop is not None
    return asyncio.run_coroutine_threadsafe(snapshot(), live.ctx.loop).result(timeout=30)


def test_api_slow_video_client_is_bounded_and_does_not_slow_the_pipeline(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(fps=30, feed={"noise": True, "bitrate_kbps": 20_000})
    items, nbytes = 20, 256 * 1024
    live.ctx.video_queue_items, live.ctx.video_queue_bytes = items, nbytes
    cam = live.hub.get("cam0")
    assert cam is not None
    # A client that never reads, with a tiny receive buffer: once the socket buffers are full, its
    # queue fills, and it is sent to the next keyframe instead of queueing more.
    sock, head = raw_ws_handshake("127.0.0.1", live.server.port, "/api/v1/cameras/cam0/video", rcvbuf=4096)
    assert b" 101 " in head
    try:
        assert wait_until(lambda: len(_video_clients(live)) == 1, 60), "no video client"
        (slow,) = _video_clients(live)
        assert wait_until(lambda: slow.skips >= 1, 60), "no skip of the client that does not read"
        # From now on it is stuck. A reading client beside it gets the stream, and the pipeline
        # keeps publishing: nothing waits for the stuck client.
        published0 = cam.video.published
        largest = (0, 0)
        sequences: list[int] = []
        with connect(f"{live.ws_url}/api/v1/cameras/cam0/video") as fast:
            for _ in range(MAX_MESSAGES):  # each recv is bounded; so is how many it may take
                if len(sequences) >= 60 and cam.video.published >= published0 + 60:
                    break
                message = fast.recv(timeout=10)
                if isinstance(message, bytes) and message[4:8] == b"moof":
                    mfhd = message.find(b"mfhd")
                    sequences.append(struct.unpack(">I", message[mfhd + 8 : mfhd + 12])[0])
                largest = max(largest, (len(slow.queue), slow.queue.nbytes))
            else:
                pytest.fail(f"{len(sequences)} fragments, {cam.video.published - published0} published")
    finally:
        sock.close()
    # Bounded: at most `items` fragments (plus the init segment's two messages riding along with
    # a keyframe) and never more than `nbytes` bytes.
    assert largest[0] <= items + 2 and largest[1] <= nbytes, largest
    assert sequences == sorted(set(sequences))  # the reader's fragments come in order, none twice
    assert cam.video.listener_errors == 0


def test_api_events_ws_sends_status_then_counts_as_they_happen(live: Live) -> None:
    with connect(f"{live.ws_url}/api/v1/cameras/cam0/events") as ws:
        messages = [json.loads(ws.recv(timeout=5)) for _ in range(6)]
    assert messages[0]["type"] == "status" and messages[0]["state"] == "streaming"
    counts = [m for m in messages if m["type"] == "count"]
    assert len(counts) >= 5
    assert {"count", "smoothed", "timestamp", "frame", "detections", "latency_ms"} <= set(counts[0])
    frames = [m["frame"] for m in counts]
    assert frames == sorted(frames) and len(set(frames)) == len(frames)
    assert len(counts[-1]["detections"]) == counts[-1]["count"]
    with connect(f"{live.ws_url}/api/v1/cameras/cam0/events?detections=false") as ws:
        lite = [json.loads(ws.recv(timeout=5)) for _ in range(3)]
    assert all("detections" not in m for m in lite if m["type"] == "count")


def test_api_events_ws_forwards_status_changes(live: Live) -> None:
    from service.types import CameraState, CameraStatus

    with connect(f"{live.ws_url}/api/v1/cameras/cam0/events?detections=false") as ws:
        ws.recv(timeout=5)
        live.hub.get("cam0").status.publish(  # type: ignore[union-attr]
            CameraStatus("cam0", CameraState.RECONNECTING, time.time(), "connection refused", 1)
        )
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            msg = json.loads(ws.recv(timeout=5))
            if msg["type"] == "status":
                break
    assert msg["state"] == "reconnecting" and msg["reconnects"] == 1
