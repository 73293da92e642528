"""The Python client and ``occupancy watch`` over HTTP/WebSocket against a real daemon."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import av
import pytest
from children import free_port
from clients_support import run_watch, wait_until

from clients.client import ClientError, CountEvent, OccupancyClient, StatusEvent


@pytest.fixture(scope="module")
def client(module_daemon: Any) -> Any:
    with OccupancyClient(f"http://127.0.0.1:{module_daemon.http_port}") as c:
        yield c


def test_rest_results_are_typed_and_follow_the_daemon(client: OccupancyClient, module_daemon: Any) -> None:
    cameras = client.cameras()
    assert [c.id for c in cameras] == ["cam0", "lobby"]
    assert cameras[0].video is not None and cameras[0].video.codec.startswith("avc1.")
    assert (cameras[0].video.width, cameras[0].video.height) == (320, 320)

    passes: dict[int, float] = {}  # frame -> the pass's timestamp, as the pipeline published it
    unsubscribe = module_daemon.hub.get("cam0").counts.subscribe(
        lambda snap: passes.__setitem__(snap.frame, snap.timestamp), replay_latest=True
    )
    try:
        count = client.count("cam0")
    finally:
        unsubscribe()
    assert count.camera == "cam0" and isinstance(count.count, int) and count.timestamp is not None
    assert count.frame in passes and count.timestamp == pytest.approx(passes[count.frame], abs=1e-3)
    detections = client.detections("cam0")
    assert detections.count == len(detections.detections) > 0
    assert all(len(d.box) == 5 and 0 <= d.score <= 1 for d in detections.detections)

    jpeg = client.snapshot("cam0")
    assert jpeg[:2] == b"\xff\xd8"

    assert client.health()["status"] in ("ok", "degraded")


def test_history_has_the_counts_that_were_published(client: OccupancyClient, module_daemon: Any) -> None:
    published: set[int] = set()
    unsubscribe = module_daemon.hub.get("cam0").counts.subscribe(lambda snap: published.add(snap.count))
    try:
        since = time.time() + 1  # whole seconds that start after the subscription
        seen = wait_until(
            lambda: client.history("cam0", since=since, until=time.time() + 2, step=1.0).points, 15
        )
        assert seen, "no history points after 15 s"
        history = client.history("cam0", since=since, until=time.time() + 1, step=1.0)
    finally:
        unsubscribe()
    assert history.camera == "cam0" and history.step == 1.0
    assert all(p.minimum <= p.count <= p.maximum for p in history.points)
    # one row per second holds a count the pipeline published in that second
    assert {p.maximum for p in history.points} <= published, (history.points, published)


def test_errors_carry_status_and_reason(client: OccupancyClient) -> None:
    with pytest.raises(ClientError) as err:
        client.count("nope")
    assert err.value.status == 404 and err.value.reason == "unknown_camera"
    with pytest.raises(ClientError) as err:
        client.history("cam0", since="yesterday")
    assert err.value.status == 422
    with pytest.raises(ClientError) as err, client.events("nope") as events:
        list(events)
    assert err.value.status == 4404
    with pytest.raises(ClientError) as err:
        OccupancyClient(f"http://127.0.0.1:{free_port()}").cameras()
    assert err.value.status == 0 and "cannot reach" in err.value.reason


def test_events_bring_status_then_counts_that_change(client: OccupancyClient) -> None:
    counts: list[int] = []
    first: Any = None
    with client.events("cam0") as events:
        deadline = time.monotonic() + 15
        for event in events:
            first = first or event
            if isinstance(event, CountEvent):
                counts.append(event.count)
            if len(set(counts)) >= 2 or time.monotonic() > deadline:
                break
    assert isinstance(first, StatusEvent) and first.state == "streaming"
    assert len(set(counts)) >= 2, f"the count never changed: {counts}"


def test_video_is_fragmented_mp4_that_pyav_decodes(client: OccupancyClient, tmp_path: Path) -> None:
    path = tmp_path / "ws.mp4"
    with client.video("cam0") as stream, path.open("wb") as out:
        for n, segment in enumerate(stream):
            if n == 0:
                assert segment[4:8] == b"ftyp"
            out.write(segment)
            if n >= 20:
                break
        assert stream.info is not None and stream.info.mime.startswith("video/mp4")
    with av.open(str(path)) as container:
        frames = list(container.decode(video=0))
    assert len(frames) >= 15 and (frames[0].width, frames[0].height) == (320, 320)


def test_watch_json_lines_then_exit_after_duration(module_daemon: Any) -> None:
    url = f"http://127.0.0.1:{module_daemon.http_port}"
    code, out, err = run_watch(["--http", url, "--json", "--duration", "2.5"])
    assert code == 0, err
    docs = [json.loads(line) for line in out.splitlines()]
    assert docs and {d["camera"] for d in docs} == {"cam0", "lobby"}
    assert any(isinstance(d["count"], int) for d in docs)
    assert docs[0]["state"] == "streaming"


def test_watch_records_a_playable_mp4_from_the_websocket(module_daemon: Any, tmp_path: Path) -> None:
    url = f"http://127.0.0.1:{module_daemon.http_port}"
    path = tmp_path / "rec.mp4"
    code, _out, err = run_watch(["--http", url, "--record", str(path), "--duration", "1"])
    assert code == 2 and "--camera" in err  # two cameras: which one?
    code, _out, err = run_watch(["--http", url, "--camera", "cam0", "--record", str(path), "--duration", "3"])
    assert code == 0, err
    assert "recorded" in err and str(path) in err, err
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        frames = list(container.decode(video=0))
    assert len(frames) >= 15, err  # ~3 s at 15 fps, from the first keyframe


def test_watch_unknown_camera_is_one_line_exit_2(module_daemon: Any) -> None:
    url = f"http://127.0.0.1:{module_daemon.http_port}"
    code, _out, err = run_watch(["--http", url, "--camera", "nope", "--duration", "1"])
    assert code == 2 and err.count("\n") == 1 and "unknown camera 'nope'" in err


def test_watch_unreachable_daemon_is_exit_1() -> None:
    code, _out, err = run_watch(["--http", f"http://127.0.0.1:{free_port()}", "--duration", "1"])
    assert code == 1 and err.count("\n") == 1 and "cannot list cameras" in err


def test_token_is_sent_as_bearer_and_as_query(daemons: Any) -> None:
    daemon = daemons.start(token="s3cret")
    url = f"http://127.0.0.1:{daemon.http_port}"
    with pytest.raises(ClientError) as err:
        OccupancyClient(url).cameras()
    assert err.value.status == 401 and err.value.unauthorized
    with pytest.raises(ClientError) as err, OccupancyClient(url).events("cam0") as events:
        list(events)
    assert err.value.status == 1008 and err.value.unauthorized
    with OccupancyClient(url, token="s3cret") as good:
        assert [c.id for c in good.cameras()] == ["cam0"]
        with good.events("cam0") as events:
            assert isinstance(next(iter(events)), StatusEvent)
    code, _, text = run_watch(["--http", url, "--duration", "1"])
    assert code == 2 and "--token" in text
    code, out, text = run_watch(["--http", url, "--token", "s3cret", "--json", "--duration", "1.5"])
    assert code == 0 and out, text
