"""Figures for the MQTT side: ``occupancy bench mqtt [--seconds S] [--hz H] [--delays MS,...] [--json]``.

Four cameras (two zones and a counting line each) on a real hub, each publishing a detection pass
``--hz`` times a second with a line crossing in every pass (so every pass changes the count, a zone,
the line totals and sends an event), for ``--seconds``, into an ``MqttPublisher`` connected to a real
mosquitto (started here on a loopback port; Debian's ``/usr/sbin/mosquitto`` by default). Once per
delay of ``--delays``: 0 connects directly; a delay of D ms puts a relay between the two that holds
everything the broker sends back (CONNACK, PUBACKs) for D ms, a slow broker (loaded, or far away).

Per run: messages the broker acknowledged per second over the run (sustained), what was offered,
events dropped (the outbox, ``mqtt.outbox``), states coalesced, what a subscriber received, and what
a hub publish costs the feeding thread (the pipeline's; median and p99, microseconds), beside the
same publishes with no publisher listening (the baseline).
"""

from __future__ import annotations

import argparse
import heapq
import json
import shutil
import socket
import statistics
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from bench.options import add_json
from service.config.model import MqttConfig
from service.hub import Hub
from service.publishers.mqtt import MqttPublisher
from service.types import CameraInfo, CountSnapshot, LineFigure, ZoneFigure

CAMERAS = 4


def _port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _wait_port(port: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"nothing listens on 127.0.0.1:{port}")


class SlowRelay:
    """A TCP relay on a loopback port to ``target``: what the target sends back is held ``delay_s``
    (each chunk on its own clock: latency, not a bandwidth cap); what the client sends goes at once."""

    def __init__(self, target: int, delay_s: float) -> None:
        self.target, self.delay_s = target, delay_s
        self.port = _port()
        self._server = socket.create_server(("127.0.0.1", self.port))
        self._stop = threading.Event()
        threading.Thread(target=self._accept, name="slow-relay", daemon=True).start()

    def _accept(self) -> None:
        self._server.settimeout(0.2)
        while not self._stop.is_set():
            try:
                client, _ = self._server.accept()
            except OSError:
                continue
            upstream = socket.create_connection(("127.0.0.1", self.target))
            threading.Thread(target=self._pump, args=(client, upstream, 0.0), daemon=True).start()
            threading.Thread(target=self._pump, args=(upstream, client, self.delay_s), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, delay_s: float) -> None:
        due: list[tuple[float, int, bytes]] = []
        ready = threading.Condition()
        counter = 0

        def write() -> None:
            while True:
                with ready:
                    while not due:
                        ready.wait()
                    when, _, data = due[0]
                    left = when - time.monotonic()
                    if left > 0:
                        ready.wait(left)
                        continue
                    heapq.heappop(due)
                if not data:
                    dst.close()
                    return
                try:
                    dst.sendall(data)
                except OSError:
                    return

        threading.Thread(target=write, daemon=True).start()
        while True:
            try:
                data = src.recv(65536)
            except OSError:
                data = b""
            with ready:
                counter += 1
                heapq.heappush(due, (time.monotonic() + delay_s, counter, data))
                ready.notify()
            if not data:
                return

    def close(self) -> None:
        self._stop.set()
        self._server.close()


def _hub() -> Hub:
    return Hub(
        [CameraInfo(f"cam{i}", f"cam{i}", "bench", zones=("a", "b"), lines=("door",)) for i in range(CAMERAS)]
    )


def _pass(camera: str, i: int, now: float) -> CountSnapshot:
    zones = (ZoneFigure("a", i % 5, 1.0, 2.0), ZoneFigure("b", (i + 2) % 5, 1.0, 2.0))
    line = LineFigure("door", i + 1, i // 2, crossings=((i, "in"),), crossed_at=(now,))
    return CountSnapshot(camera, i % 9, float(i % 9), now, frame=i, zones=zones, lines=(line,))


def one_run(broker_port: int, delay_ms: float, seconds: float, hz: float) -> dict[str, Any]:
    """One run against the broker on ``broker_port`` (through a :class:`SlowRelay` when ``delay_ms``)."""
    import paho.mqtt.client as paho
    from paho.mqtt.enums import CallbackAPIVersion

    relay = SlowRelay(broker_port, delay_ms / 1000.0) if delay_ms > 0 else None
    received = [0]
    sub = paho.Client(CallbackAPIVersion.VERSION2, client_id=f"bench-sub-{delay_ms}")
    sub.on_message = lambda *_: received.__setitem__(0, received[0] + 1)
    sub.connect("127.0.0.1", broker_port)
    sub.subscribe("bench/#", qos=1)
    sub.loop_start()
    hub = _hub()
    cfg = MqttConfig(
        enabled=True, port=relay.port if relay else broker_port, base_topic="bench", discovery=False
    )
    pub = MqttPublisher(hub, cfg).start()
    deadline = time.monotonic() + 15
    while not pub.stats().connected and time.monotonic() < deadline:
        time.sleep(0.05)
    start_stats = pub.stats()
    i, costs, elapsed = _drive(hub.cameras(), hz, seconds)
    end_stats = pub.stats()
    pub.close()
    sub.loop_stop()
    sub.disconnect()
    if relay is not None:
        relay.close()
    costs.sort()
    return {
        "delay_ms": delay_ms,
        "passes_per_s": round(i * CAMERAS / elapsed, 1),
        "offered_per_s": round(i * CAMERAS * 6 / elapsed, 1),  # count, state, 2 zones, line, crossing
        "acknowledged_per_s": round((end_stats.published - start_stats.published) / elapsed, 1),
        "events_dropped": end_stats.dropped,
        "states_coalesced": end_stats.coalesced,
        "waiting_at_end": end_stats.waiting,
        "received_by_subscriber": received[0],
        "hub_publish_us": {
            "median": round(statistics.median(costs), 1),
            "p99": round(costs[int(0.99 * len(costs))], 1),
        },
    }


def _drive(cams: list[Any], hz: float, seconds: float) -> tuple[int, list[float], float]:
    """Publish a pass on every camera ``hz`` times a second for ``seconds``: ``(passes, hub publish
    costs in us, elapsed s)``."""
    costs: list[float] = []
    i, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < seconds:
        now = time.time()
        for cam in cams:
            began = time.perf_counter()
            cam.counts.publish(_pass(cam.info.id, i, now))
            costs.append((time.perf_counter() - began) * 1e6)
        i += 1
        time.sleep(max(0.0, t0 + i / hz - time.monotonic()))
    return i, costs, time.monotonic() - t0


def baseline_us(hz: float, seconds: float = 2.0) -> dict[str, float]:
    """The hub publish cost of the same passes with no publisher listening (median and p99, us)."""
    _, costs, _ = _drive(_hub().cameras(), hz, seconds)
    costs.sort()
    return {"median": round(statistics.median(costs), 1), "p99": round(costs[int(0.99 * len(costs))], 1)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each run (default 10)")
    parser.add_argument(
        "--hz", type=float, default=25.0, help="detection passes per camera per second (default 25)"
    )
    parser.add_argument(
        "--delays", default="0,50,250", help="broker reply delays in ms, one run each (default 0,50,250)"
    )
    parser.add_argument(
        "--mosquitto",
        default=shutil.which("mosquitto") or "/usr/sbin/mosquitto",
        help="the broker binary (default: mosquitto on PATH, else /usr/sbin/mosquitto)",
    )
    add_json(parser)


def run(args: argparse.Namespace) -> int:
    from service.errors import UsageError

    if not Path(args.mosquitto).is_file():
        raise UsageError(f"--mosquitto {args.mosquitto}: no such file (apt-get install mosquitto)")
    delays = [float(d) for d in str(args.delays).split(",") if d.strip()]
    port = _port()
    with tempfile.TemporaryDirectory() as tmp:
        conf = Path(tmp) / "mosquitto.conf"
        conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\nuser root\n")
        broker = subprocess.Popen(
            [args.mosquitto, "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        try:
            _wait_port(port)
            baseline = baseline_us(args.hz)
            results = [one_run(port, d, args.seconds, args.hz) for d in delays]
        finally:
            broker.terminate()
            broker.wait(5)
    if args.json:
        doc = {
            "cameras": CAMERAS,
            "hz": args.hz,
            "seconds": args.seconds,
            "baseline_us": baseline,
            "runs": results,
        }
        print(json.dumps(doc))
        return 0
    print(f"{CAMERAS} cameras x {args.hz:g} passes/s, {args.seconds:g} s per run (6 messages a pass):")
    print(
        f"  no publisher (baseline): hub publish median {baseline['median']:.1f} us, p99 {baseline['p99']:.1f} us"
    )
    for r in results:
        us = r["hub_publish_us"]
        print(
            f"  broker delay {r['delay_ms']:5.0f} ms: offered {r['offered_per_s']:7.1f}/s, acknowledged "
            f"{r['acknowledged_per_s']:7.1f}/s, events dropped {r['events_dropped']}, states coalesced "
            f"{r['states_coalesced']}, received {r['received_by_subscriber']}; hub publish median "
            f"{us['median']:.1f} us, p99 {us['p99']:.1f} us"
        )
    return 0
