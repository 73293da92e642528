"""Bearer token, open health/metrics, CORS and the WebSocket Origin check, on a live server."""

from __future__ import annotations

import time

import pytest
from api_support import Live, raw_ws_handshake
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from service.types import CameraState, CameraStatus

TOKEN = "s3cret-token"
PROTECTED = [
    "/api/v1/cameras",
    "/api/v1/cameras/cam0",
    "/api/v1/cameras/cam0/count",
    "/api/v1/cameras/cam0/detections",
    "/api/v1/cameras/cam0/history",
    "/api/v1/cameras/cam0/snapshot.jpg",
    "/api/v1/cameras/cam0/stream.mjpeg?frames=1",
    "/api/v1/cameras/nope/count",  # no camera ids leak without the token
    "/metrics",
]


@pytest.fixture
def secured(serve) -> Live:  # type: ignore[no-untyped-def]
    return serve(token=TOKEN)


def test_api_every_route_needs_the_token(secured: Live) -> None:
    with secured.client() as http:
        for path in PROTECTED:
            for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": f"Basic {TOKEN}"}):
                resp = http.get(path, headers=headers)
                assert resp.status_code == 401, (path, headers)
                assert resp.headers["www-authenticate"].startswith("Bearer")
                assert resp.json()["error"] == "unauthorized"
            assert http.get(path, headers={"Authorization": f"Bearer {TOKEN}"}).status_code in (200, 404), (
                path
            )
            sep = "&" if "?" in path else "?"
            assert http.get(f"{path}{sep}token={TOKEN}").status_code in (200, 404), path
        assert http.get("/api/v1/health").status_code == 200  # open by default


def test_api_open_health_without_the_token_says_only_up_or_degraded(serve) -> None:  # type: ignore[no-untyped-def]
    live: Live = serve(token=TOKEN, cameras=2)
    live.hub.degraded["store"] = "disk full: /var/lib/occupancy"
    cam1 = live.hub.get("cam1")
    assert cam1 is not None
    cam1.status.publish(
        CameraStatus("cam1", CameraState.FAILED, time.time(), "connection refused by 10.0.0.5")
    )
    with live.client() as http:
        for params in ({}, {"token": "wrong"}):
            resp = http.get("/api/v1/health", params=params)
            assert resp.status_code == 200
            assert resp.json() == {"status": "degraded"}  # no camera ids, states or error details
            assert "cam" not in resp.text and "10.0.0.5" not in resp.text and "disk" not in resp.text
        full = http.get("/api/v1/health", headers={"Authorization": f"Bearer {TOKEN}"}).json()
    assert full["status"] == "degraded" and full["cameras"] == {"cam0": "streaming", "cam1": "failed"}
    assert full["degraded"]["camera:cam1"] == "failed: connection refused by 10.0.0.5"
    assert full["degraded"]["store"].startswith("disk full")


def test_api_health_and_metrics_openness_is_configurable(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(token=TOKEN, open_health=False, open_metrics=True)
    with live.client() as http:
        assert http.get("/api/v1/health").status_code == 401
        assert http.get("/metrics").status_code == 200
        assert http.get("/api/v1/health", params={"token": TOKEN}).status_code == 200


def test_api_environment_token_overrides_the_config(serve, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("OCCUPANCY_TOKEN", "from-env")
    live = serve(token=TOKEN)
    with live.client() as http:
        assert http.get("/api/v1/cameras", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 401
        assert http.get("/api/v1/cameras", headers={"Authorization": "Bearer from-env"}).status_code == 200


@pytest.mark.parametrize("kind", ["video", "events"])
def test_api_websockets_without_the_token_close_with_1008(secured: Live, kind: str) -> None:
    for suffix in ("", "?token=wrong"):
        with (
            connect(f"{secured.ws_url}/api/v1/cameras/cam0/{kind}{suffix}") as ws,
            pytest.raises(ConnectionClosed),
        ):
            ws.recv(timeout=5)
        assert ws.close_code == 1008 and "unauthorized" in (ws.close_reason or "")
    with connect(f"{secured.ws_url}/api/v1/cameras/cam0/{kind}?token={TOKEN}") as ws:
        assert ws.recv(timeout=5)
    headers = {"Authorization": f"Bearer {TOKEN}"}
    with connect(f"{secured.ws_url}/api/v1/cameras/cam0/{kind}", additional_headers=headers) as ws:
        assert ws.recv(timeout=5)


def test_api_websocket_origin_is_checked(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(cors_origins=["http://dashboard.example"])
    url = f"{live.ws_url}/api/v1/cameras/cam0/events"
    with pytest.raises(InvalidStatus) as refused:
        connect(url, origin="http://evil.example", open_timeout=5)  # type: ignore[arg-type]
    assert refused.value.response.status_code == 403
    with connect(url, origin="http://dashboard.example") as ws:  # type: ignore[arg-type]
        assert ws.recv(timeout=5)
    same = f"http://127.0.0.1:{live.server.port}"
    with connect(url, origin=same) as ws:  # type: ignore[arg-type]
        assert ws.recv(timeout=5)
    sock, head = raw_ws_handshake("127.0.0.1", live.server.port, "/api/v1/cameras/cam0/events")  # no Origin
    sock.close()
    assert b" 101 " in head


def test_api_websocket_cross_origin_refused_without_cors_list(live: Live) -> None:
    with pytest.raises(InvalidStatus):
        connect(f"{live.ws_url}/api/v1/cameras/cam0/video", origin="http://localhost:9999", open_timeout=5)  # type: ignore[arg-type]


def test_api_cors_headers_only_for_listed_origins(serve) -> None:  # type: ignore[no-untyped-def]
    live = serve(cors_origins=["http://dashboard.example"])
    with live.client() as http:
        ok = http.get("/api/v1/cameras", headers={"Origin": "http://dashboard.example"})
        other = http.get("/api/v1/cameras", headers={"Origin": "http://evil.example"})
        pre = http.options(
            "/api/v1/cameras",
            headers={
                "Origin": "http://dashboard.example",
                "Access-Control-Request-Method": "GET",
                "Access-Control-Request-Headers": "Authorization",
            },
        )
    assert ok.headers["access-control-allow-origin"] == "http://dashboard.example"
    assert "access-control-allow-origin" not in other.headers
    assert pre.status_code == 200 and "authorization" in pre.headers["access-control-allow-headers"].lower()


def test_api_no_cors_headers_by_default(live: Live) -> None:
    with live.client() as http:
        resp = http.get("/api/v1/cameras", headers={"Origin": "http://dashboard.example"})
    assert "access-control-allow-origin" not in resp.headers
