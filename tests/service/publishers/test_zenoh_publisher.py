"""ZenohPublisher on loopback: real sessions (peer, client of a router, router), the real hub."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh
from polling import wait_until
from zenoh_support import (
    RouterProcess,
    free_port,
    open_session,
    queryable_matched,
    subscribed,
    subscriber_matched,
)

from clients.wire import decode_video_attachment
from service.config.model import ZenohConfig
from service.hub import Hub
from service.publishers.zenoh import ZenohPublisher
from service.store.history import HistoryStore
from service.types import CameraInfo, CameraState, CameraStatus, CountSnapshot, Detection, VideoSample

pytestmark = pytest.mark.timeout(60)


def make_hub(*cams: str) -> Hub:
    return Hub([CameraInfo(id=c, name=c, source=f"file:{c}.mp4") for c in cams])


def snapshot(cam: str, count: int, frame: int, ts: float | None = None) -> CountSnapshot:
    dets = tuple(Detection((10.0 * i, 20.0, 30.0, 60.0, 15.0), 0.9) for i in range(count))
    return CountSnapshot(cam, count, float(count), ts if ts is not None else time.time(), frame, dets)


def test_peer_publishes_every_kind_with_its_encoding_and_qos() -> None:
    port = free_port()
    hub = make_hub("cam0")
    cfg = ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], key_prefix="site/a")
    with (
        ZenohPublisher(hub, cfg) as pub,
        subscribed("site/a/**", mode="peer", connect=[f"tcp/127.0.0.1:{port}"]) as got,
    ):
        assert wait_until(lambda: pub.connected, 10)
        assert subscriber_matched(pub, "site/a/cam0/count"), "the subscription never reached the publisher"
        cam = hub.get("cam0")
        assert cam is not None
        cam.counts.publish(snapshot("cam0", 3, frame=7, ts=1_767_268_800.5))
        cam.status.publish(CameraStatus("cam0", CameraState.STREAMING, 1_767_268_801.0, "ok"))
        au = b"\x00\x00\x00\x01\x67" + bytes(100)
        cam.video.publish(VideoSample("cam0", au, pts=90_000, keyframe=True, timestamp=1.5, sequence=42))
        assert got.wait_for(
            lambda: got.on("/count") and got.on("/detections") and got.on("/video") and got.on("/status"),
            10,
        )

    count = got.json_on("/count")[-1]
    assert count == {
        "v": 1,
        "camera": "cam0",
        "count": 3,
        "smoothed": 3.0,
        "timestamp": "2026-01-01T12:00:00.500Z",
        "frame": 7,
        "carried": False,
        "carried_s": 0.0,
    }
    assert got.on("/count")[-1]["key"] == "site/a/cam0/count"
    assert got.on("/count")[-1]["encoding"] == "application/json"
    assert got.on("/count")[-1]["priority"] == zenoh.Priority.DATA_HIGH
    dets = got.json_on("/detections")[-1]
    assert len(dets["detections"]) == 3 and dets["detections"][1]["bbox"] == [10.0, 20.0, 30.0, 60.0, 15.0]
    assert got.json_on("/status")[-1]["state"] == "streaming"
    video = got.on("/video")[-1]
    assert video["payload"] == au
    assert video["encoding"] == "video/h264"
    assert video["congestion_control"] == zenoh.CongestionControl.DROP
    assert video["express"] is True
    att = decode_video_attachment(video["attachment"])
    assert (att.pts, att.keyframe, att.sequence, att.timestamp) == (90_000, True, 42, 1.5)


def test_client_of_router_and_count_queryable() -> None:
    router = RouterProcess(free_port()).start()
    hub = make_hub("cam0", "cam1")
    cfg = ZenohConfig(mode="client", connect=[router.endpoint], publish_video=False)
    pub = ZenohPublisher(hub, cfg).start()
    querier = open_session("client", connect=[router.endpoint])
    try:
        assert wait_until(lambda: pub.connected, 10)
        assert queryable_matched(querier, "occupancy/cam0/count", "occupancy/cam1/count")
        replies = list(querier.get("occupancy/cam0/count", timeout=3))
        assert len(replies) == 1 and replies[0].err is not None  # nothing counted yet
        assert json.loads(replies[0].err.payload.to_bytes())["error"] == "no_count"
        hub.get("cam0").counts.publish(snapshot("cam0", 2, frame=1))  # type: ignore[union-attr]
        hub.get("cam1").counts.publish(snapshot("cam1", 5, frame=9))  # type: ignore[union-attr]
        replies = list(querier.get("occupancy/*/count", timeout=3))
        docs = {json.loads(r.ok.payload.to_bytes())["camera"]: r for r in replies if r.ok is not None}
        assert set(docs) == {"cam0", "cam1"}
        assert json.loads(docs["cam1"].ok.payload.to_bytes())["count"] == 5  # type: ignore[union-attr]
        assert str(docs["cam1"].ok.key_expr) == "occupancy/cam1/count"  # type: ignore[union-attr]
    finally:
        querier.close()
        pub.close()
        router.stop()


def test_router_mode_accepts_clients() -> None:
    port = free_port()
    hub = make_hub("cam0")
    cfg = ZenohConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"], publish_video=False)
    with (
        ZenohPublisher(hub, cfg) as pub,
        subscribed("occupancy/*/count", connect=[f"tcp/127.0.0.1:{port}"]) as got,
    ):
        assert wait_until(lambda: pub.connected, 10)
        assert subscriber_matched(pub, "occupancy/cam0/count"), (
            "the client's subscription never reached the router"
        )
        hub.get("cam0").counts.publish(snapshot("cam0", 4, frame=3))  # type: ignore[union-attr]
        assert got.wait_for(lambda: bool(got.on("/count")), 30)
        assert got.json_on("/count")[-1]["count"] == 4


def test_history_queryable_answers_ranges_and_rejects_bad_parameters(tmp_path: Path) -> None:
    store = HistoryStore(tmp_path, flush_interval_s=0.05)
    base = 1_767_268_800.0
    for i in range(10):
        store.record(snapshot("cam0", i % 4, frame=i, ts=base + i))
    assert store.flush()
    port = free_port()
    hub = make_hub("cam0")
    cfg = ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], publish_video=False)
    with ZenohPublisher(hub, cfg, store) as pub:
        querier = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
        try:
            assert wait_until(lambda: pub.connected, 10)
            assert queryable_matched(querier, "occupancy/cam0/history")

            def ask(params: str) -> zenoh.Reply:
                replies = list(querier.get(f"occupancy/cam0/history?{params}", timeout=3))
                assert len(replies) == 1
                return replies[0]

            doc = json.loads(ask(f"since={base + 2};until={base + 6}").ok.payload.to_bytes())  # type: ignore[union-attr]
            assert [p["t"] for p in doc["points"]] == [base + 2, base + 3, base + 4, base + 5]
            assert [p["count"] for p in doc["points"]] == [2, 3, 0, 1]
            assert doc["camera"] == "cam0" and doc["v"] == 1 and doc["step"] is None
            doc = json.loads(
                ask("since=2026-01-01T12:00:00Z;until=2026-01-01T12:00:10Z;step=5").ok.payload.to_bytes()  # type: ignore[union-attr]
            )
            assert [(p["samples"], p["min"], p["max"]) for p in doc["points"]] == [(5, 0, 3), (5, 0, 3)]
            for bad, word in (
                ("since=yesterday", "since"),
                (f"since={base + 5};until={base}", "before"),
                ("step=-1", "step"),
                ("colour=red", "unknown"),
            ):
                reply = ask(bad)
                assert reply.err is not None, bad
                err = json.loads(reply.err.payload.to_bytes())
                assert err["error"] == "bad_parameter" and word in err["detail"], (bad, err)
        finally:
            querier.close()
    store.close()


def test_history_queryable_without_store_says_so() -> None:
    port = free_port()
    cfg = ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], publish_video=False)
    with ZenohPublisher(make_hub("cam0"), cfg, None) as pub:
        querier = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
        try:
            assert wait_until(lambda: pub.connected, 10)
            assert queryable_matched(querier, "occupancy/cam0/history")
            replies = list(querier.get("occupancy/cam0/history", timeout=3))
            assert replies[0].err is not None
            assert json.loads(replies[0].err.payload.to_bytes())["error"] == "history_unavailable"
        finally:
            querier.close()


def test_status_carries_the_counting_object_and_goes_out_again_when_it_changes() -> None:
    from service.types import Agreement, CountingPhase, CountingStatus

    port = free_port()
    hub = make_hub("cam0")
    cfg = ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"])
    learning = CountingStatus(
        "teacher", CountingPhase.LEARNING, Agreement(), 1_767_268_800.0, "learning this camera"
    )
    proven = CountingStatus(
        "sarm", CountingPhase.PROVEN, Agreement(0.93, 0.2, 30), 1_767_268_900.0, "counting with SARM"
    )
    cam = hub.get("cam0")
    assert cam is not None
    cam.counting.publish(learning)
    with (
        ZenohPublisher(hub, cfg) as pub,
        subscribed("occupancy/*/status", mode="peer", connect=[f"tcp/127.0.0.1:{port}"]) as got,
    ):
        assert wait_until(lambda: pub.connected, 10)
        assert subscriber_matched(pub, "occupancy/cam0/status"), (
            "the subscription never reached the publisher"
        )
        cam.status.publish(CameraStatus("cam0", CameraState.STREAMING, 1_767_268_801.0, "ok"))
        assert got.wait_for(
            lambda: any(d["state"] == "streaming" and d.get("counting") for d in got.json_on("/status")), 10
        )
        cam.counting.publish(proven)
        assert got.wait_for(
            lambda: any((d.get("counting") or {}).get("phase") == "proven" for d in got.json_on("/status")),
            10,
        )
    docs = got.json_on("/status")
    first = next(d for d in docs if d["state"] == "streaming")
    assert first["counting"]["detector"] == "teacher"
    assert first["counting"]["phase"] == "learning" and first["counting"]["agreement"] == {
        "ap50": None,
        "count_error": None,
        "count_bias": None,
        "frames": 0,
    }
    last = docs[-1]
    assert last["state"] == "streaming" and last["counting"]["detector"] == "sarm"
    assert last["counting"]["agreement"] == {
        "ap50": 0.93,
        "count_error": 0.2,
        "count_bias": None,
        "frames": 30,
    }
