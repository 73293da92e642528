"""A loopback Zenoh mesh: a router process, two count publishers as clients, ``occupancy aggregate``.

The publishers are real hubs with real ``ZenohPublisher``s in their own processes (the daemon's
Zenoh side without camera and detector: counts follow a known function of the frame index, so each
total the aggregator publishes can be checked exactly). Kills are SIGKILL.
"""

from __future__ import annotations

import json
import re
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

from children import ROUTER_SCRIPT, Child, free_port
from polling import wait_until

REPO = Path(__file__).resolve().parents[2]
STALE_AFTER_S = 1.5
pytestmark = [pytest.mark.timeout(120)]

PUBLISHER = """
import sys, time
from service.config.model import ZenohConfig
from service.hub import Hub
from service.publishers.zenoh import ZenohPublisher
from service.types import CameraInfo, CountSnapshot
endpoint, cam, k = sys.argv[1], sys.argv[2], int(sys.argv[3])
hub = Hub([CameraInfo(id=cam, name=cam, source="test")])
pub = ZenohPublisher(hub, ZenohConfig(mode="client", connect=[endpoint], publish_video=False),
                     retry_initial_s=0.2, retry_max_s=1.0).start()
print("up", flush=True)
frame = 0
while True:  # 10 detection passes per second; count = (frame * k) % 7
    hub.get(cam).counts.publish(CountSnapshot(cam, (frame * k) % 7, 0.0, time.time(), frame))
    frame += 1
    time.sleep(0.1)
"""


def expected(cam: str, frame: int) -> int:
    return (frame * {"a": 1, "b": 3}[cam]) % 7


class Totals:
    """Every total document the test's own client session receives on ``occupancy/_total/*``."""

    def __init__(self) -> None:
        self.docs: list[tuple[float, dict[str, Any]]] = []
        self._cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.docs.append((time.monotonic(), json.loads(sample.payload.to_bytes())))
            self._cond.notify_all()

    def wait_for(
        self, predicate: Callable[[dict[str, Any]], bool], timeout: float, after: float = 0.0
    ) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for t, d in self.docs[seen:]:
                    if t >= after and predicate(d):
                        return d
                seen = len(self.docs)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no matching total within {timeout} s; last: {self.docs[-1:]}")
                self._cond.wait(min(left, 0.1))

    def of(self, group: str, after: float = 0.0) -> list[dict[str, Any]]:
        with self._cond:
            return [d for t, d in self.docs if d["group"] == group and t >= after]


def check_exact(doc: dict[str, Any]) -> None:
    """A total equals the sum (site) or max (hall) of the fresh cameras' counts it reports."""
    cams = {c["camera"]: c for c in doc["cameras"]}
    for c in cams.values():
        if c["count"] is not None:
            assert c["count"] == expected(c["camera"], c["frame"]), c
    fresh = [cams[c]["count"] for c in doc["fresh"]]
    want = max(fresh, default=0) if doc["group"] == "hall" else sum(fresh)
    assert doc["total"] == want, doc


@pytest.fixture
def mesh(tmp_path: Path) -> Iterator[dict[str, Any]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = Child([sys.executable, "-c", ROUTER_SCRIPT, endpoint]).start()
    pubs = {
        cam: Child([sys.executable, "-c", PUBLISHER, endpoint, cam, str(k)]).start()
        for cam, k in (("a", 1), ("b", 3))
    }
    config = tmp_path / "aggregate.yaml"
    config.write_text(
        "zenoh: {mode: client}\n"
        "republish_s: 1\n"
        "groups:\n"
        "  site: {cameras: [a, b]}\n"
        "  hall:\n    cameras: [a, b]\n    overlaps: [{cameras: [a, b], combine: max}]\n"
    )
    aggregate = Child(
        [
            sys.executable,
            "-m",
            "service",
            "aggregate",
            "--config",
            str(config),
            "--zenoh-connect",
            endpoint,
            "--http",
            "127.0.0.1:0",
            "--stale-after",
            str(STALE_AFTER_S),
        ]
    ).start()
    match = re.search(r"(http://127\.0\.0\.1:\d+)/api/v1/totals", aggregate.first_line)
    assert match, aggregate.first_line
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5(
        "connect/retry", '{"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}'
    )
    session = zenoh.open(conf)
    totals = Totals()
    sub = session.declare_subscriber("occupancy/_total/*", totals)
    yield {"router": router, "pubs": pubs, "totals": totals, "url": match.group(1), "session": session}
    sub.undeclare()
    session.close()
    aggregate.stop()
    assert aggregate.proc is not None and aggregate.proc.returncode == 0, aggregate.stderr_tail()
    for pub in pubs.values():
        pub.kill()
    router.stop()


def test_totals_are_the_sum_over_time_stale_on_sigkill_and_rejoin(mesh: dict[str, Any]) -> None:
    totals: Totals = mesh["totals"]
    complete = lambda d: d["group"] == "site" and d["complete"]  # noqa: E731
    totals.wait_for(complete, 15)
    site_totals = lambda: {d["total"] for d in totals.of("site") if d["complete"]}  # noqa: E731
    assert wait_until(lambda: len(site_totals()) >= 3, 60), "the totals do not follow the changing counts"
    site = [d for d in totals.of("site") if d["complete"]]
    for doc in site + totals.of("hall"):
        check_exact(doc)
    assert len({d["total"] for d in site}) >= 3, "the totals follow the changing counts"

    reply = httpx.get(f"{mesh['url']}/api/v1/totals/site", timeout=5)
    assert reply.status_code == 200
    check_exact(reply.json())
    assert httpx.get(f"{mesh['url']}/api/v1/totals/nowhere", timeout=5).status_code == 404
    assert {g["group"] for g in httpx.get(f"{mesh['url']}/api/v1/totals", timeout=5).json()["groups"]} == {
        "site",
        "hall",
    }
    replies = list(mesh["session"].get("occupancy/_total/site", timeout=3))
    assert replies and replies[0].ok is not None
    check_exact(json.loads(replies[0].ok.payload.to_bytes()))

    killed = time.monotonic()
    mesh["pubs"]["b"].kill()
    stale = totals.wait_for(lambda d: d["group"] == "site" and d["stale"] == ["b"], 60, after=killed)
    check_exact(stale)
    assert stale["fresh"] == ["a"]
    print(
        f"camera b marked stale {time.monotonic() - killed:.2f} s after SIGKILL (stale_after {STALE_AFTER_S} s)"
    )

    restarted = time.monotonic()
    mesh["pubs"]["b"].start()
    back = totals.wait_for(complete, 15, after=restarted)
    check_exact(back)
    print(f"camera b rejoined {time.monotonic() - restarted:.2f} s after its restart")


def test_router_restart_everyone_reconnects_by_themselves(mesh: dict[str, Any]) -> None:
    totals: Totals = mesh["totals"]
    complete = lambda d: d["group"] == "site" and d["complete"]  # noqa: E731
    totals.wait_for(complete, 15)
    before = [d for d in totals.of("site") if d["complete"]][-1]  # the newest before the kill
    mesh["router"].kill()
    session: zenoh.Session = mesh["session"]
    assert wait_until(lambda: not list(session.info.routers_zid()), 30), "the killed router still linked"
    mesh["router"].start()
    restarted = time.monotonic()
    frames_before = {c["camera"]: c["frame"] for c in before["cameras"]}
    after = totals.wait_for(
        lambda d: complete(d) and all(c["frame"] > frames_before[c["camera"]] for c in d["cameras"]),
        20,
        after=restarted,
    )
    check_exact(after)
    print(f"totals complete again {time.monotonic() - restarted:.2f} s after the router restart")
