"""Zone visit and line crossing history over HTTP: the real app on a real uvicorn server over a real
SQLite history store; ranges, limits, summaries, unknown zones and lines, bad ranges, OpenAPI."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from figure_history import T0, figure_store

from service.api import create_app
from service.api.server import ApiServer
from service.config.model import HttpConfig
from service.hub import Hub
from service.store import HistoryStore
from service.types import CameraInfo


@pytest.fixture
def store(tmp_path: Path) -> Iterator[HistoryStore]:
    history = figure_store(tmp_path)
    yield history
    history.close()


def _serve(history: HistoryStore | None) -> ApiServer:
    config = HttpConfig(host="127.0.0.1", port=0)
    hub = Hub([CameraInfo("lobby", "Lobby", "x", zones=("desk", "sofa"), lines=("door",))])
    server = ApiServer(create_app(hub, history, config), config)
    server.start()
    return server


@pytest.fixture
def http(store: HistoryStore) -> Iterator[httpx.Client]:
    server = _serve(store)
    try:
        with httpx.Client(base_url=server.url, timeout=10) as client:
            yield client
    finally:
        server.stop(2.0)


def test_zone_history_lists_visits_in_the_range_with_a_summary(http: httpx.Client) -> None:
    r = http.get("/api/v1/cameras/lobby/zones/desk/history", params={"since": T0, "until": T0 + 60})
    assert r.status_code == 200
    body = r.json()
    assert body["camera"] == "lobby" and body["zone"] == "desk" and body["v"] == 1
    assert body["since"] == "2026-01-01T12:00:00.000Z" and body["until"] == "2026-01-01T12:01:00.000Z"
    assert body["summary"] == {"visits": 3, "mean_dwell_s": 6.0, "max_dwell_s": 10.0}
    assert body["truncated"] is False
    assert body["visits"][0] == {
        "track_id": 1,
        "entered_at": "2026-01-01T12:00:00.000Z",
        "left_at": "2026-01-01T12:00:10.000Z",
        "dwell_s": 10.0,
    }
    assert [v["track_id"] for v in body["visits"]] == [1, 2, 3]

    first = http.get(
        "/api/v1/cameras/lobby/zones/desk/history", params={"since": T0, "until": T0 + 60, "limit": 1}
    ).json()
    assert len(first["visits"]) == 1 and first["truncated"] is True and first["summary"]["visits"] == 3

    iso = http.get(  # a visit belongs to the range holding its end; ISO 8601 times work too
        "/api/v1/cameras/lobby/zones/desk/history",
        params={"since": "2026-01-01T12:00:11Z", "until": "2026-01-01T12:01:00Z"},
    ).json()
    assert [v["track_id"] for v in iso["visits"]] == [3] and iso["summary"]["max_dwell_s"] == 2.0

    empty = http.get("/api/v1/cameras/lobby/zones/sofa/history", params={"since": T0, "until": T0 + 60})
    assert empty.json()["visits"] == [] and empty.json()["summary"] == {
        "visits": 0, "mean_dwell_s": 0.0, "max_dwell_s": 0.0
    }  # fmt: skip


def test_line_history_lists_crossings_with_in_out_totals_of_the_range(http: httpx.Client) -> None:
    body = http.get("/api/v1/cameras/lobby/lines/door/history", params={"since": T0, "until": T0 + 10}).json()
    assert body["line"] == "door" and body["summary"] == {"in": 2, "out": 1} and body["truncated"] is False
    assert body["crossings"] == [
        {"track_id": 1, "direction": "in", "timestamp": "2026-01-01T12:00:05.000Z"},
        {"track_id": 2, "direction": "in", "timestamp": "2026-01-01T12:00:06.250Z"},
        {"track_id": 3, "direction": "out", "timestamp": "2026-01-01T12:00:06.250Z"},
    ]
    whole = http.get(
        "/api/v1/cameras/lobby/lines/door/history", params={"since": T0, "until": T0 + 60, "limit": 2}
    ).json()
    assert whole["summary"] == {"in": 2, "out": 2} and len(whole["crossings"]) == 2 and whole["truncated"]


@pytest.mark.parametrize(
    ("path", "status", "code"),
    [
        ("/api/v1/cameras/lobby/zones/kitchen/history", 404, "unknown_zone"),
        ("/api/v1/cameras/lobby/lines/desk/history", 404, "unknown_line"),  # a zone's id is not a line's
        ("/api/v1/cameras/nope/zones/desk/history", 404, "unknown_camera"),
        ("/api/v1/cameras/lobby/zones/desk/history?since=1767268900&until=1767268800", 422, "invalid_range"),
        ("/api/v1/cameras/lobby/lines/door/history?since=yesterday", 422, "invalid_time"),
        ("/api/v1/cameras/lobby/lines/door/history?limit=0", 422, "invalid_request"),
        ("/api/v1/cameras/lobby/zones/no%20such/history", 422, "invalid_request"),
    ],
)
def test_bad_requests_are_json_errors_with_a_reason(http: httpx.Client, path: str, status: int, code: str) -> None:  # fmt: skip
    r = http.get(path)
    assert r.status_code == status and r.headers["content-type"].startswith("application/json")
    body = r.json()
    assert body["error"] == code and body["detail"]
    if code in ("unknown_zone", "unknown_line"):
        assert "lobby" in body["detail"] and path.split("/")[6] in body["detail"]


def test_without_a_history_store_the_routes_answer_503() -> None:
    server = _serve(None)
    try:
        r = httpx.get(f"{server.url}/api/v1/cameras/lobby/lines/door/history", timeout=10)
        unknown = httpx.get(f"{server.url}/api/v1/cameras/lobby/lines/gone/history", timeout=10)
    finally:
        server.stop(2.0)
    assert r.status_code == 503 and r.json()["error"] == "history_unavailable"
    assert unknown.status_code == 404  # the line's existence is checked first


def test_openapi_documents_both_routes_and_their_documents(http: httpx.Client) -> None:
    spec = http.get("/openapi.json").json()
    zone = spec["paths"]["/api/v1/cameras/{camera_id}/zones/{zone_id}/history"]["get"]
    line = spec["paths"]["/api/v1/cameras/{camera_id}/lines/{line_id}/history"]["get"]
    assert zone["operationId"] == "get_zone_history" and line["operationId"] == "get_line_history"
    assert {"since", "until", "limit"} <= {p["name"] for p in zone["parameters"]}
    ref = zone["responses"]["200"]["content"]["application/json"]["schema"]["$ref"]
    schema = spec["components"]["schemas"][ref.rsplit("/", 1)[1]]
    assert {"summary", "visits", "truncated", "since", "until"} <= set(schema["properties"])
    assert "404" in line["responses"] and "422" in line["responses"]
    summary = spec["components"]["schemas"]["CrossingSummaryDoc"]
    assert set(summary["properties"]) == {"in", "out"}
