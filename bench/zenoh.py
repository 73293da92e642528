"""Figures for the Zenoh side: ``occupancy bench zenoh [--json]`` (loopback, ~20 s).

1. What a hub publish (one count + one 50 kB access unit) costs the pipeline's thread: no
   listener (baseline), with the ZenohPublisher and a healthy subscriber, and with a subscriber
   whose callback sleeps 0.2 s per sample (median and p99, microseconds).
2. Count latency, hub publish -> subscriber callback, peer to peer and through a router (p50/p95).
"""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time

import zenoh

from bench.options import add_json
from service.config.model import ZenohConfig
from service.hub import Hub
from service.publishers.zenoh import ZenohPublisher
from service.types import CameraInfo, CountSnapshot, VideoSample


def _port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _session(mode: str, connect: list[str] = (), listen: list[str] = ()) -> zenoh.Session:  # type: ignore[assignment]
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen) or ["tcp/127.0.0.1:0"]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return zenoh.open(conf)


def _pct(values: list[float], q: float) -> float:
    return sorted(values)[min(len(values) - 1, int(q * len(values)))]


def hub_cost(kind: str, n: int = 400) -> tuple[float, float, dict[str, int]]:
    """(median us, p99 us, publisher stats) of count+video hub publishes at ~200 Hz."""
    hub = Hub([CameraInfo("cam0", "cam0", "bench")])
    cam = hub.get("cam0")
    assert cam is not None
    port = _port()
    pub = sub_session = None
    if kind != "baseline":
        pub = ZenohPublisher(hub, ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"])).start()
        sub_session = _session("peer", connect=[f"tcp/127.0.0.1:{port}"])
        release = threading.Event()
        sleep_s = 0.2 if kind == "slow subscriber" else 0.0
        sub_session.declare_subscriber("occupancy/**", lambda _s: release.wait(sleep_s) if sleep_s else None)
        deadline = time.monotonic() + 10
        while not pub.connected and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
    payload = bytes(50_000)
    costs = []
    for i in range(n):
        t0 = time.perf_counter()
        cam.counts.publish(CountSnapshot("cam0", i % 5, float(i % 5), time.time(), i))
        cam.video.publish(VideoSample("cam0", payload, i * 3000, i % 30 == 0, time.time(), i))
        costs.append((time.perf_counter() - t0) * 1e6)
        time.sleep(0.005)
    stats: dict[str, int] = {}
    if pub is not None:
        time.sleep(0.3)
        stats = pub.stats()
        if kind == "slow subscriber":
            release.set()
        assert sub_session is not None
        sub_session.close()
        pub.close()
    return statistics.median(costs), _pct(costs, 0.99), stats


def latency(via_router: bool, n: int = 200) -> tuple[float, float]:
    """(p50 ms, p95 ms) from ``counts.publish`` to the subscriber's callback."""
    hub = Hub([CameraInfo("cam0", "cam0", "bench")])
    cam = hub.get("cam0")
    assert cam is not None
    port = _port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = _session("router", listen=[endpoint]) if via_router else None
    if via_router:
        cfg = ZenohConfig(mode="client", connect=[endpoint], publish_video=False)
        sub_session = _session("client", connect=[endpoint])
    else:
        cfg = ZenohConfig(mode="peer", listen=[endpoint], publish_video=False)
        sub_session = _session("peer", connect=[endpoint])
    pub = ZenohPublisher(hub, cfg).start()
    sent: dict[int, float] = {}
    got: list[float] = []

    def on_count(sample: zenoh.Sample) -> None:
        frame = json.loads(sample.payload.to_bytes())["frame"]
        if frame in sent:
            got.append((time.perf_counter() - sent.pop(frame)) * 1e3)

    sub_session.declare_subscriber("occupancy/*/count", on_count)
    deadline = time.monotonic() + 10
    while not pub.connected and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    for i in range(n):
        sent[i] = time.perf_counter()
        cam.counts.publish(CountSnapshot("cam0", 1, 1.0, time.time(), i))
        time.sleep(0.02)
    time.sleep(0.3)
    sub_session.close()
    pub.close()
    if router is not None:
        router.close()
    return _pct(got, 0.5), _pct(got, 0.95)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_json(parser)


def run(args: argparse.Namespace) -> int:
    costs = {kind: hub_cost(kind) for kind in ("baseline", "healthy subscriber", "slow subscriber")}
    latencies = {via_router: latency(via_router) for via_router in (False, True)}
    if args.json:
        print(
            json.dumps(
                {
                    "hub_publish_us": {
                        kind: {"median": med, "p99": p99, "stats": stats}
                        for kind, (med, p99, stats) in costs.items()
                    },
                    "count_latency_ms": {
                        ("client via router" if via_router else "peer to peer"): {"p50": p50, "p95": p95}
                        for via_router, (p50, p95) in latencies.items()
                    },
                }
            )
        )
        return 0
    print("hub publish cost on the pipeline's thread (count + 50 kB access unit), 400 publishes:")
    for kind, (med, p99, stats) in costs.items():
        extra = (
            f"  video published {stats['video_published']}, dropped {stats['video_dropped']};"
            f" counts published {stats['counts_published']}, coalesced {stats['counts_coalesced']}"
            if stats
            else ""
        )
        print(f"  {kind:20s} median {med:7.1f} us  p99 {p99:7.1f} us{extra}")
    for via_router, (p50, p95) in latencies.items():
        print(
            f"count latency hub -> subscriber, {'client via router' if via_router else 'peer to peer'}: "
            f"p50 {p50:.2f} ms  p95 {p95:.2f} ms"
        )
    return 0
