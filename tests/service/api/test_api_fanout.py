"""The bounded handoff from the pipeline thread and the per-client send queues."""

from __future__ import annotations

import asyncio
import threading

from service.api.fanout import EventsClient, InitSegment, VideoClient
from service.api.inbox import LoopInbox


def test_api_inbox_never_blocks_the_producer_and_counts_drops() -> None:
    loop = asyncio.new_event_loop()
    got: list[tuple[list[int], int]] = []
    inbox: LoopInbox[int] = LoopInbox(loop, lambda items, dropped: got.append((items, dropped)), maxlen=8)
    producer = threading.Thread(target=lambda: [inbox.put(i) for i in range(20)])
    producer.start()
    producer.join(1)
    assert not producer.is_alive()  # the loop was not running: the producer still returned at once
    loop.run_until_complete(asyncio.sleep(0))
    loop.close()
    assert got == [(list(range(12, 20)), 12)]  # the newest 8 kept, the 12 oldest dropped and counted
    inbox.put(99)  # a closed loop is not an error for the producer


def _init(epoch: int) -> InitSegment:
    return InitSegment(epoch, '{"type": "init"}', b"I" * 100, b"sps", b"pps")


def test_api_video_client_skips_to_the_next_keyframe_when_full() -> None:
    client = VideoClient(max_items=6, max_bytes=10_000)
    init = _init(1)
    assert client.offer(init, b"P" * 10, keyframe=False)  # before any keyframe: nothing queued
    assert len(client.queue) == 0
    assert client.offer(init, b"K" * 10, keyframe=True)
    assert len(client.queue) == 3  # init text, init segment, keyframe
    for _ in range(3):
        assert client.offer(init, b"P" * 10, keyframe=False)
    assert not client.offer(init, b"P" * 10, keyframe=False)  # 7th item: full
    assert len(client.queue) == 0 and client.skips == 1 and client.waiting_for_keyframe
    assert client.offer(init, b"P" * 10, keyframe=False) and len(client.queue) == 0
    assert client.offer(init, b"K" * 10, keyframe=True)
    assert len(client.queue) == 3  # the init never went out, so it is queued again


def test_api_video_client_does_not_resend_an_init_it_has_received() -> None:
    client = VideoClient(max_items=100, max_bytes=100_000)
    init = _init(1)
    client.offer(init, b"K", keyframe=True)
    loop = asyncio.new_event_loop()
    for _ in range(3):
        _, tag = loop.run_until_complete(client.queue.get())
        client.sent(tag)
    assert client.init_sent == 1 and client.fragments_sent == 1
    client.offer(init, b"K", keyframe=True)
    assert len(client.queue) == 1  # only the fragment
    client.offer(_init(2), b"K", keyframe=True)  # new parameter sets: new init first
    assert len(client.queue) == 4
    loop.close()


def test_api_events_client_drops_its_oldest_messages() -> None:
    client = EventsClient(detections=False, max_items=3)
    for i in range(5):
        client.offer(f"m{i}")
    loop = asyncio.new_event_loop()
    texts = [loop.run_until_complete(client.queue.get())[0] for _ in range(3)]
    loop.close()
    assert texts == ["m2", "m3", "m4"] and client.dropped == 2
