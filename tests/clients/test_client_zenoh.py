"""The Zenoh client and ``occupancy watch --zenoh`` against a real daemon through a real router.

The router is an in-process Zenoh session in mode "router" listening on 127.0.0.1 (scouting off);
the daemon and the client both connect to it as Zenoh clients.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import av
import pytest
import zenoh
from children import free_port
from clients_support import Daemons, run_watch, wait_until

from clients.client import ClientError, CountEvent, ZenohOccupancyClient


@pytest.fixture(scope="module")
def router() -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    yield endpoint
    session.close()


@pytest.fixture(scope="module")
def zenoh_daemon(
    router: str, scene_weights: Path, scene_clip: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Any]:
    runner = Daemons(scene_weights, scene_clip, tmp_path_factory.mktemp("zdata"))
    daemon = runner.start(zenoh_connect=[router])
    cam = daemon.hub.get("cam0")
    wait_until(lambda: cam.counts.latest is not None, 30)
    yield daemon
    runner.close()


@pytest.fixture
def zc(router: str, zenoh_daemon: Any) -> Iterator[ZenohOccupancyClient]:
    with ZenohOccupancyClient(connect=[router]) as client:
        yield client


def test_latest_count_from_the_queryable(zc: ZenohOccupancyClient, zenoh_daemon: Any) -> None:
    passes: dict[int, float] = {}  # frame -> the pass's timestamp, as the pipeline published it
    unsubscribe = zenoh_daemon.hub.get("cam0").counts.subscribe(
        lambda snap: passes.__setitem__(snap.frame, snap.timestamp), replay_latest=True
    )
    try:
        count = wait_until(lambda: _try(lambda: zc.latest_count("cam0")), 10)
    finally:
        unsubscribe()
    assert count is not None and count.camera == "cam0" and isinstance(count.count, int)
    assert count.frame in passes and count.timestamp == pytest.approx(passes[count.frame], abs=1e-3)
    assert [c.camera for c in zc.latest_counts()] == ["cam0"]
    with pytest.raises(ClientError) as err:
        zc.latest_count("nope", timeout=0.5)
    assert err.value.status == 404


def _try(call: Any) -> Any:
    try:
        return call()
    except ClientError:
        return None


def test_history_from_the_queryable_and_bad_parameters(zc: ZenohOccupancyClient) -> None:
    history = wait_until(lambda: (h := zc.history("cam0", step=1.0)).points and h, 10)
    assert history and history.camera == "cam0" and history.step == 1.0
    assert all(p.minimum <= p.count <= p.maximum for p in history.points)
    with pytest.raises(ClientError) as err:
        zc.history("cam0", since="not-a-time")
    assert "since" in err.value.detail


def test_subscribed_counts_arrive_and_change(zc: ZenohOccupancyClient) -> None:
    seen: list[CountEvent] = []
    changed = threading.Event()

    def on_count(event: CountEvent) -> None:
        seen.append(event)
        if len({e.count for e in seen}) >= 2:
            changed.set()

    with zc.subscribe_counts(on_count):
        assert changed.wait(15), f"counts did not change: {[e.count for e in seen]}"
    assert all(e.camera == "cam0" for e in seen)


EXIT_WITHOUT_CLOSE = """
import sys, threading
from clients.client import ZenohOccupancyClient
zc = ZenohOccupancyClient(connect=[sys.argv[1]])
got = threading.Event()
counts = []
zc.subscribe_counts(lambda e: (counts.append(e), len(counts) >= 3 and got.set()))
video = zc.video_samples("cam0")
print("got" if got.wait(20) else "nothing", flush=True)
"""


def test_a_program_that_exits_without_closing_its_subscriptions_exits(router: str, zenoh_daemon: Any) -> None:
    # with Python callbacks on zenoh's threads, such a process hung at exit every time
    for _ in range(3):
        done = subprocess.run(
            [sys.executable, "-c", EXIT_WITHOUT_CLOSE, router],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=Path(__file__).parents[2],
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert done.stdout.strip() == "got"


def test_video_samples_are_annexb_with_pts_and_mux_into_mp4(zc: ZenohOccupancyClient, tmp_path: Path) -> None:
    from clients.record import AnnexBRecorder

    path = tmp_path / "zenoh.mp4"
    recorder = AnnexBRecorder(path)
    samples = []
    with zc.video_samples("cam0", idle_timeout=5) as subscription:
        for sample in subscription:
            samples.append(sample)
            recorder.write(sample)
            if recorder.samples >= 20:
                break
    recorder.close()
    assert any(s.keyframe and s.data.startswith((b"\x00\x00\x00\x01", b"\x00\x00\x01")) for s in samples)
    pts = [s.pts for s in samples]
    assert pts == sorted(pts)
    with av.open(str(path)) as container:
        frames = list(container.decode(video=0))
    assert len(frames) == recorder.samples and (frames[0].width, frames[0].height) == (320, 320)


def test_watch_over_zenoh_prints_counts_and_records(router: str, zenoh_daemon: Any, tmp_path: Path) -> None:
    path = tmp_path / "watch.mp4"
    code, out, err = run_watch(["--zenoh", router, "--json", "--record", str(path), "--duration", "3"])
    assert code == 0, err
    docs = [json.loads(line) for line in out.splitlines()]
    assert docs and {d["camera"] for d in docs} == {"cam0"}
    assert "recorded" in err
    with av.open(str(path)) as container:
        assert len(list(container.decode(video=0))) >= 10
