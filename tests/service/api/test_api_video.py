"""The fMP4 video WebSocket and the events WebSocket on a live server."""

from __future__ import annotations

import json
import statistics
import struct
import time
from pathlib import Path

import av
import pytest
from api_support import HEIGHT, WIDTH, Live, raw_ws_handshake
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect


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


def test_api_slow_video_client_is_bounded_and_does_not_slow_the_pipeline(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(fps=30, feed={"noise": True, "bitrate_kbps": 20_000})
    live.ctx.video_queue_items, live.ctx.video_queue_bytes = 20, 256 * 1024
    live.feed.wait_frames(30)
    base_n = len(live.feed.stats.publish_s)
    time.sleep(1.0)
    baseline = live.feed.stats.publish_s[base_n:]
    frames0, t0 = live.feed.stats.frames, time.perf_counter()
    # A client that never reads, with a tiny receive buffer, next to a client that reads.
    slow, head = raw_ws_handshake("127.0.0.1", live.server.port, "/api/v1/cameras/cam0/video", rcvbuf=4096)
    assert b" 101 " in head
    try:
        with connect(f"{live.ws_url}/api/v1/cameras/cam0/video") as fast:
            fast.recv(timeout=5)
            fast.recv(timeout=5)
            n = len(live.feed.stats.publish_s)
            received = 0
            sizes = []
            deadline = time.monotonic() + 4.0
            while time.monotonic() < deadline:
                sizes.append(len(fast.recv(timeout=5)))
                received += 1
            during = live.feed.stats.publish_s[n:]
            fps = (live.feed.stats.frames - frames0) / (time.perf_counter() - t0)
            clients = live.ctx.video(live.hub.get("cam0")).clients  # type: ignore[arg-type]
            queued = [c.queue for c in clients]
            skips = live.ctx.clients.skips["cam0"]
    finally:
        slow.close()
    assert skips >= 1  # the slow client was sent to the next keyframe instead of queueing more
    assert all(len(q) <= 20 and q.nbytes <= 256 * 1024 for q in queued)
    assert received >= 90  # the reading client kept getting ~30 fragments/s
    assert fps > 27
    assert statistics.median(during) < max(5 * statistics.median(baseline), 2e-4)
    assert max(during) < 0.02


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
