"""Zenoh faults on loopback: no router at start, a router killed and restarted, a slow subscriber."""

from __future__ import annotations

import statistics
import threading
import time

import pytest
from children import Child, zenoh_script
from polling import wait_until
from zenoh_support import Collector, RouterProcess, free_port, open_session, subscribed, subscriber_matched

from service.config.model import ZenohConfig
from service.hub import Hub
from service.publishers.zenoh import ZenohPublisher
from service.types import CameraInfo, CountSnapshot, VideoSample

pytestmark = pytest.mark.timeout(90)


def make_hub(*cams: str) -> Hub:
    return Hub([CameraInfo(id=c, name=c, source=f"file:{c}.mp4") for c in cams])


def snap(cam: str, count: int, frame: int) -> CountSnapshot:
    return CountSnapshot(cam, count, float(count), time.time(), frame)


def test_no_router_at_start_keeps_retrying_then_publishes_the_latest_count() -> None:
    router = RouterProcess(free_port())
    hub = make_hub("cam0")
    cfg = ZenohConfig(mode="client", connect=[router.endpoint], publish_video=False)
    pub = ZenohPublisher(hub, cfg, retry_initial_s=0.2, retry_max_s=0.5)
    pub.start()  # returns although nothing is reachable (waiting for the network would hang here)
    assert not pub.connected, "start() must not wait for the network"
    cam = hub.get("cam0")
    assert cam is not None
    try:
        for frame in range(20):  # the pipeline keeps going while nothing is reachable
            cam.counts.publish(snap("cam0", 6, frame))
        assert wait_until(lambda: pub.stats()["session_open_failures"] >= 2, 10)
        assert not pub.connected
        router.start()
        with subscribed("occupancy/*/count", connect=[router.endpoint]) as got:
            # no new count from the pipeline: the latest one is published again once connected
            assert got.wait_for(lambda: bool(got.on("/count")), 15), pub.stats()
            assert got.json_on("/count")[-1]["frame"] == 19
            assert pub.stats()["republished"] >= 1
    finally:
        pub.close()
        router.stop()


def test_router_killed_and_restarted_publishing_resumes_by_itself() -> None:
    router = RouterProcess(free_port()).start()
    hub = make_hub("cam0")
    cfg = ZenohConfig(mode="client", connect=[router.endpoint], publish_video=False)
    pub = ZenohPublisher(hub, cfg, republish_s=0).start()  # reconnect detection only, no heartbeat
    cam = hub.get("cam0")
    assert cam is not None
    try:
        assert wait_until(lambda: pub.connected, 10)
        router.kill()  # SIGKILL: no goodbye on the link
        for frame in range(5):
            cam.counts.publish(snap("cam0", 2, frame))  # published into the void, never blocks
        router.start()
        with subscribed("occupancy/*/count", connect=[router.endpoint]) as got:
            assert got.wait_for(lambda: bool(got.on("/count")), 15), pub.stats()
            assert got.json_on("/count")[-1]["frame"] == 4  # the latest count, published again
            cam.counts.publish(snap("cam0", 8, 5))
            assert got.wait_for(lambda: any(d["frame"] == 5 for d in got.json_on("/count")), 30)
            assert pub.stats()["neighbour_changes"] >= 2
    finally:
        pub.close()  # returns (bounded by close_timeout_s) though the link went down and up again
        router.stop()
    assert pub.session is None


def test_slow_subscriber_never_stalls_the_hub() -> None:
    """A subscriber whose callback blocks: the hub's publishes (the pipeline's side) all return while
    it is still blocked, and what it could not take is dropped or coalesced, never queued without end."""
    port = free_port()
    hub = make_hub("cam0")
    cfg = ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"])
    release = threading.Event()
    slow_session = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
    slow = Collector(on_sample=lambda _s: release.wait(60))  # blocked until the burst is over
    pub = ZenohPublisher(hub, cfg, video_buffer=4).start()
    sub = slow_session.declare_subscriber("occupancy/**", slow)
    cam = hub.get("cam0")
    assert cam is not None
    durations: list[float] = []
    burst_done = threading.Event()

    def burst() -> None:
        payload = bytes(200_000)  # a large access unit so that queues fill fast
        for i in range(300):  # 15 fps for 20 s of video compressed into a burst
            t0 = time.perf_counter()
            cam.video.publish(
                VideoSample("cam0", payload, pts=i * 6000, keyframe=i % 30 == 0, timestamp=0, sequence=i)
            )
            cam.counts.publish(snap("cam0", i % 5, i))
            durations.append(time.perf_counter() - t0)
        burst_done.set()

    try:
        assert wait_until(lambda: pub.connected, 10)
        assert subscriber_matched(pub, "occupancy/cam0/video"), (
            "the slow subscriber never reached the publisher"
        )
        threading.Thread(target=burst, daemon=True).start()
        assert burst_done.wait(50), "a hub publish waited on the blocked subscriber"
        arrived = len(slow.samples)
        stats = pub.stats()
    finally:
        release.set()
        sub.undeclare()
        slow_session.close()
        pub.close()
    median_us = statistics.median(durations) * 1e6
    print(f"hub publish (video+count) with a blocked subscriber: median {median_us:.0f} us")
    assert arrived < 300, "the subscriber was blocked, so most samples cannot have arrived"
    assert stats["video_dropped"] + stats["counts_coalesced"] > 0, stats


SUBSCRIBER = zenoh_script(
    "client",
    "connect/endpoints",
    setup='sub = session.declare_subscriber("occupancy/**", lambda s: None)',
)


def test_dead_subscriber_behind_a_router_never_stalls_the_hub() -> None:
    """A subscriber process frozen with SIGSTOP (its socket open, reading nothing) while video flows."""
    import os
    import signal
    import sys

    router = RouterProcess(free_port()).start()
    frozen = Child([sys.executable, "-c", SUBSCRIBER, router.endpoint]).start()
    assert frozen.proc is not None and frozen.first_line.startswith("up")
    hub = make_hub("cam0")
    pub = ZenohPublisher(hub, ZenohConfig(mode="client", connect=[router.endpoint])).start()
    cam = hub.get("cam0")
    assert cam is not None
    durations: list[float] = []
    try:
        with subscribed("occupancy/*/count", connect=[router.endpoint]) as healthy:
            assert wait_until(lambda: pub.connected, 10)
            assert subscriber_matched(pub, "occupancy/cam0/video"), "the frozen subscriber was never matched"
            os.kill(frozen.proc.pid, signal.SIGSTOP)
            payload = bytes(200_000)

            def feed() -> None:
                for i in range(150):  # 30 fps for 5 s: 30 MB toward a reader that reads nothing
                    t0 = time.perf_counter()
                    cam.video.publish(VideoSample("cam0", payload, i * 3000, i % 30 == 0, time.time(), i))
                    cam.counts.publish(snap("cam0", i % 5, i))
                    durations.append(time.perf_counter() - t0)
                    time.sleep(1 / 30)

            feeder = threading.Thread(target=feed, daemon=True)
            feeder.start()
            feeder.join(60)  # a publish that waited on the frozen reader would hold the feeder for good
            assert not feeder.is_alive(), (
                f"the hub stalled after {len(durations)} of 150 samples: {pub.stats()}"
            )
            assert healthy.wait_for(lambda: any(d["frame"] >= 140 for d in healthy.json_on("/count")), 10), (
                pub.stats(),
                len(healthy.samples),
            )
    finally:
        frozen.kill()
        pub.close()
        router.stop()
    print(f"hub publish with a frozen subscriber: max {max(durations) * 1e3:.2f} ms; {pub.stats()}")
    assert len(durations) == 150
