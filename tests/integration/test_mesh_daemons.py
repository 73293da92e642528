"""Two real daemons (``occupancy serve`` on rendered clips) as Zenoh clients of a router, and the
aggregator: totals are the sum of the daemons' counts; a SIGKILLed daemon turns stale and rejoins
after its restart; a restarted router is rejoined by everyone by themselves.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from test_mesh_aggregate import ROUTER_SCRIPT, Child, Totals, free_port, wait_until

from service.aggregate.config import AggregateConfig
from service.aggregate.service import Aggregator

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))
import daemon_media as dm

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]
STALE_AFTER_S = 3.0


def daemon_config(path: Path, cam: str, clip: Path, weights: Path, endpoint: str, data: Path) -> Path:
    path.write_text(
        json.dumps(  # JSON is YAML
            {
                "cameras": [{"id": cam, "source": str(clip), "loop": True}],
                "model": {"detector": "sarm", "weights": str(weights), "detect_hz": 4, "threads": 1},
                "video": {"max_side": 320},
                "zenoh": {"mode": "client", "connect": [endpoint], "publish_video": False},
                "http": {"host": "127.0.0.1", "port": 0},
                "data_dir": str(data),
            }
        )
    )
    return path


def test_two_daemons_through_a_router(tmp_path: Path) -> None:
    weights = dm.make_tiny_weights(tmp_path / "tiny.pt")
    clip = dm.make_clip(tmp_path / "clip.mp4", frames=30, width=320, height=320, fps=15)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = Child([sys.executable, "-c", ROUTER_SCRIPT, endpoint]).start()
    daemons = {
        cam: Child(
            [
                sys.executable,
                "-m",
                "service",
                "serve",
                "--config",
                str(daemon_config(tmp_path / f"{cam}.yaml", cam, clip, weights, endpoint, tmp_path / cam)),
            ]
        )
        for cam in ("east", "west")
    }
    agg = Aggregator(
        AggregateConfig.model_validate(
            {
                "zenoh": {"mode": "client", "connect": [endpoint]},
                "stale_after_s": STALE_AFTER_S,
                "republish_s": 1,
                "groups": {"floor": {"cameras": ["east", "west"]}},
            }
        )
    ).start()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    totals = Totals()
    published: dict[tuple[str, int], int] = {}  # (camera, frame) -> count, as the daemons sent them
    lock = threading.Lock()

    def on_count(sample: zenoh.Sample) -> None:
        doc = json.loads(sample.payload.to_bytes())
        with lock:
            published[(doc["camera"], doc["frame"])] = doc["count"]

    subs = [
        session.declare_subscriber("occupancy/_total/*", totals),
        session.declare_subscriber("occupancy/*/count", on_count),
    ]

    def check(doc: dict[str, Any]) -> None:
        cams = {c["camera"]: c for c in doc["cameras"]}
        with lock:
            for cam in doc["fresh"]:
                assert published.get((cam, cams[cam]["frame"])) == cams[cam]["count"], (cam, doc)
        assert doc["total"] == sum(cams[c]["count"] for c in doc["fresh"]), doc

    complete = lambda d: d["complete"]  # noqa: E731

    def complete_and_seen(doc: dict[str, Any]) -> bool:
        """Complete, and every fresh camera's count also reached this test's own subscriber (which
        may miss samples while it reconnects to a restarted router, as any client may)."""
        with lock:
            return doc["complete"] and all(
                (c["camera"], c["frame"]) in published for c in doc["cameras"] if c["camera"] in doc["fresh"]
            )

    try:
        for child in daemons.values():
            child.start(timeout=60)
            assert child.first_line.startswith("serving http://"), child.first_line
        totals.wait_for(complete, 30)

        def complete_docs_seen() -> list[dict[str, Any]]:
            """Two complete totals or more, once the counts they sum reached this test's subscriber too."""
            docs = [d for d in totals.of("floor") if d["complete"]]
            return docs if len(docs) >= 2 and all(complete_and_seen(d) for d in docs) else []

        docs = wait_until(complete_docs_seen, 60)
        assert docs, [d for d in totals.of("floor") if d["complete"]]
        for doc in docs:
            check(doc)

        killed = time.monotonic()
        daemons["west"].kill()
        stale = totals.wait_for(lambda d: d["stale"] == ["west"], 60, after=killed)
        check(stale)
        print(f"west stale {time.monotonic() - killed:.2f} s after SIGKILL (stale_after {STALE_AFTER_S} s)")

        restarted = time.monotonic()
        daemons["west"].start(timeout=60)
        check(totals.wait_for(complete, 30, after=restarted))
        print(f"west rejoined {time.monotonic() - restarted:.2f} s after its restart")

        router.kill()
        assert wait_until(lambda: not list(session.info.routers_zid()), 30), "the killed router still linked"
        router.start()
        restarted = time.monotonic()
        check(totals.wait_for(complete_and_seen, 20, after=restarted + 0.5))
        print(f"totals complete {time.monotonic() - restarted:.2f} s after the router restart")
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()
        agg.close()
        for child in daemons.values():
            child.stop()
        router.stop()
    for cam, child in daemons.items():
        assert child.proc is not None and child.proc.returncode == 0, f"{cam}: SIGTERM must exit 0"
