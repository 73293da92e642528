"""REST endpoints on a live server: success and failure paths."""

from __future__ import annotations

import time

import cv2
import numpy as np
from api_support import HEIGHT, WIDTH, Live, MemoryHistory
from polling import wait_until


def test_api_health_reports_cameras_and_degraded_parts(live: Live) -> None:
    with live.client() as http:
        body = http.get("/api/v1/health").json()
        assert body["status"] == "ok" and body["cameras"] == {"cam0": "streaming"}
        live.hub.degraded["store"] = "disk full"
        body = http.get("/api/v1/health")
    assert body.status_code == 200
    assert body.json()["status"] == "degraded" and body.json()["degraded"] == {"store": "disk full"}


def test_api_cameras_list_and_one(live: Live) -> None:
    with live.client() as http:
        cams = http.get("/api/v1/cameras").json()
        one = http.get("/api/v1/cameras/cam0").json()
    assert [c["id"] for c in cams] == ["cam0"]
    cam = cams[0]
    assert cam["state"] == "streaming" and cam["fps"] > 0 and isinstance(cam["count"], int)
    assert cam["video"]["width"] == WIDTH and cam["video"]["codec"].startswith("avc1.")
    assert one["id"] == "cam0" and one["name"] == "Camera 0"


def test_api_count_and_detections_follow_the_hub(live: Live) -> None:
    with live.client() as http:
        count = http.get("/api/v1/cameras/cam0/count").json()
        dets = http.get("/api/v1/cameras/cam0/detections").json()

        def later_pass() -> dict[str, object] | None:
            doc: dict[str, object] = http.get("/api/v1/cameras/cam0/count").json()
            return doc if doc["frame"] != count["frame"] else None

        later = wait_until(later_pass, 30)
    assert set(count) == {
        "v", "camera", "count", "smoothed", "timestamp", "frame", "carried", "carried_s", "counting"
    }  # fmt: skip
    assert count["counting"] is None  # a bare hub: no daemon said which detector counts
    assert count["camera"] == "cam0" and count["timestamp"].endswith("Z") and count["count"] >= 1
    assert later is not None and later["frame"] > count["frame"]  # type: ignore[operator]
    assert dets["count"] == len(dets["detections"]) and len(dets["detections"][0]["bbox"]) == 5


def test_api_count_before_first_pass_is_null(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(cameras=2)  # cam1's feed never starts
    with live.client() as http:
        body = http.get("/api/v1/cameras/cam1/count").json()
        snap = http.get("/api/v1/cameras/cam1/snapshot.jpg")
    assert body["count"] is None and body["frame"] is None
    assert snap.status_code == 503 and snap.json()["error"] == "no_frame_yet"


def test_api_unknown_camera_is_404_everywhere(live: Live) -> None:
    with live.client() as http:
        for path in ("", "/count", "/detections", "/history", "/snapshot.jpg", "/stream.mjpeg"):
            resp = http.get(f"/api/v1/cameras/nope{path}")
            assert resp.status_code == 404, path
            assert resp.json() == {"error": "unknown_camera", "detail": "no camera with id 'nope'"}


def test_api_bad_path_and_method_errors_are_json(live: Live) -> None:
    with live.client() as http:
        bad_id = http.get("/api/v1/cameras/a%20b/count")
        missing = http.get("/api/v1/nothing")
        method = http.post("/api/v1/cameras")
    assert bad_id.status_code == 422 and bad_id.json()["error"] == "invalid_request"
    assert "camera_id" in bad_id.json()["detail"]
    assert missing.status_code == 404 and missing.json()["error"] == "not_found"
    assert method.status_code == 405 and method.json()["error"] == "method_not_allowed"


def test_api_snapshot_is_the_latest_frame_encoded_once(live: Live) -> None:
    with live.client() as http:
        resp = http.get("/api/v1/cameras/cam0/snapshot.jpg")
        live.feed.stop()  # frames stop: further snapshots come from the cache
        first = http.get("/api/v1/cameras/cam0/snapshot.jpg")
        encodes = live.ctx.jpeg(live.hub.get("cam0")).encodes  # type: ignore[arg-type]
        again = http.get("/api/v1/cameras/cam0/snapshot.jpg")
    assert resp.status_code == 200 and resp.headers["content-type"] == "image/jpeg"
    img = cv2.imdecode(np.frombuffer(resp.content, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (HEIGHT, WIDTH, 3)
    assert again.content == first.content and live.ctx.jpeg(live.hub.get("cam0")).encodes == encodes  # type: ignore[arg-type]


def test_api_mjpeg_stream_sends_distinct_jpeg_parts(live: Live) -> None:
    with live.client() as http:
        resp = http.get("/api/v1/cameras/cam0/stream.mjpeg", params={"fps": 10, "frames": 3})
        too_fast = http.get("/api/v1/cameras/cam0/stream.mjpeg", params={"fps": 100})
    assert resp.headers["content-type"].startswith("multipart/x-mixed-replace; boundary=")
    boundary = resp.headers["content-type"].split("boundary=")[1].encode()
    parts = [p for p in resp.content.split(b"--" + boundary) if p.strip()]
    assert len(parts) == 3
    jpegs = [p.split(b"\r\n\r\n", 1)[1].rstrip(b"\r\n") for p in parts]
    assert all(
        cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR).shape == (HEIGHT, WIDTH, 3) for j in jpegs
    )
    assert len(set(jpegs)) == 3
    assert too_fast.status_code == 422


def test_api_history_windows_steps_and_limits(serve) -> None:  # type: ignore[no-untyped-def]
    now = time.time()
    rows = [(now - 3000 + 10 * i, i % 5, float(i % 5)) for i in range(300)]
    history = MemoryHistory({"cam0": rows})
    live = serve(history=history)
    with live.client() as http:
        default = http.get("/api/v1/cameras/cam0/history").json()
        _, since, until, step, limit = history.calls[-1]
        iso = http.get(
            "/api/v1/cameras/cam0/history",
            params={"since": "1970-01-01T00:00:00Z", "until": str(now + 10), "step": 600, "limit": 3},
        ).json()
    assert abs(until - now) < 60 and abs((until - since) - 3600) < 1e-6 and step is None and limit == 1000
    assert len(default["points"]) == 300 and default["step"] is None
    p = default["points"][1]
    assert p["min"] == p["max"] == 1 and p["start"].endswith("Z") and abs(p["t"] - rows[1][0]) < 1e-6
    assert iso["since"] == "1970-01-01T00:00:00.000Z" and iso["step"] == 600
    assert len(iso["points"]) <= 3 and iso["points"][0]["samples"] >= 1


def test_api_history_rejects_bad_times_with_a_reason(live: Live) -> None:
    with live.client() as http:
        cases = {
            "since=yesterday": "invalid_time",
            "until=2026-13-01": "invalid_time",
            "since=nan": "invalid_time",
            "since=200&until=100": "invalid_range",
            "since=100&until=100": "invalid_range",
            "step=0": "invalid_request",
            "step=-5": "invalid_request",
            "limit=0": "invalid_request",
            "limit=1000000": "invalid_request",
        }
        for query, code in cases.items():
            resp = http.get(f"/api/v1/cameras/cam0/history?{query}")
            assert resp.status_code == 422, query
            assert resp.json()["error"] == code, query
            assert resp.json()["detail"], query
        reason = http.get("/api/v1/cameras/cam0/history?since=yesterday").json()["detail"]
    assert "since" in reason and "yesterday" in reason


def test_api_history_without_store_is_503(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(history=None)
    with live.client() as http:
        resp = http.get("/api/v1/cameras/cam0/history")
    assert resp.status_code == 503 and resp.json()["error"] == "history_unavailable"


def test_api_metrics_exposes_camera_and_client_figures(live: Live) -> None:
    def latency_observed() -> str | None:
        text = http.get("/metrics").text
        observed = [
            ln for ln in text.splitlines() if ln.startswith("occupancy_frame_to_count_latency_seconds_count")
        ]
        return text if observed and float(observed[0].split()[-1]) > 0 else None

    with live.client() as http:
        text = wait_until(latency_observed, 30)
    assert text is not None, "no frame-to-count latency observed"
    for name in (
        'occupancy_camera_fps{camera="cam0"}',
        'occupancy_camera_detect_hz{camera="cam0"}',
        'occupancy_camera_count{camera="cam0"}',
        'occupancy_frames_in_total{camera="cam0"}',
        'occupancy_frames_dropped_total{camera="cam0"}',
        'occupancy_reconnects_total{camera="cam0"}',
        'occupancy_api_clients{camera="cam0",kind="video"}',
        'occupancy_camera_state{camera="cam0",state="streaming"} 1.0',
        'occupancy_frame_to_count_latency_seconds_bucket{camera="cam0",le="0.025"}',
    ):
        assert name in text, name


def test_api_openapi_has_stable_ids_models_and_error_schema(live: Live) -> None:
    with live.client() as http:
        doc = http.get("/openapi.json").json()
        docs = http.get("/docs")
    ops = {op["operationId"] for path in doc["paths"].values() for op in path.values()}
    assert {
        "get_health",
        "list_cameras",
        "get_camera",
        "get_count",
        "get_detections",
        "get_history",
        "get_snapshot",
        "get_mjpeg_stream",
        "get_metrics",
    } <= ops
    count = doc["paths"]["/api/v1/cameras/{camera_id}/count"]["get"]["responses"]
    assert count["404"]["content"]["application/json"]["schema"]["$ref"].endswith("/ErrorBody")
    assert count["422"]["content"]["application/json"]["schema"]["$ref"].endswith("/ErrorBody")
    assert doc["components"]["schemas"]["CountDoc"]["examples"]
    assert docs.status_code == 200 and "swagger" in docs.text.lower()


def test_api_mjpeg_clients_are_capped(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(max_video_clients=1)
    with live.client() as http, http.stream("GET", "/api/v1/cameras/cam0/stream.mjpeg") as first:
        parts = first.iter_bytes()  # kept: a dropped iterator would close the stream
        next(parts)
        second = http.get("/api/v1/cameras/cam0/stream.mjpeg")
    assert second.status_code == 503 and second.json()["error"] == "too_many_clients"
    assert second.headers["retry-after"] == "5"
