"""Track ids on the boxes over HTTP and the events WebSocket (real uvicorn, the real hub)."""

from __future__ import annotations

import json
import time
from typing import Any

from api_support import Live
from polling import wait_until
from websockets.sync.client import connect

from service.types import CountSnapshot, Detection, LineFigure, ZoneFigure


def _snapshot(camera: str, frame: int) -> CountSnapshot:
    dets = (
        Detection((100.0, 120.0, 30.0, 60.0, 15.0), 0.9, track_id=7),
        Detection((300.0, 320.0, 30.0, 60.0, 40.0), 0.5, track_id=None),  # a track not confirmed yet
    )
    return CountSnapshot(camera, 2, 2.0, time.time(), frame, dets)


def test_detections_carry_track_ids_over_http_and_ws(serve) -> None:  # type: ignore[no-untyped-def]
    live: Live = serve(cameras=2)  # cam1 stays silent: only the snapshots published here
    cam = live.hub.get("cam1")
    assert cam is not None
    url = f"{live.ws_url}/api/v1/cameras/cam1/events"
    with connect(url, origin=live.url) as ws:  # type: ignore[arg-type]

        def published_count() -> dict[str, Any] | None:
            """Publish the snapshot (again: until the socket is subscribed); the next count event."""
            cam.counts.publish(_snapshot("cam1", 5))
            try:
                event: dict[str, Any] = json.loads(ws.recv(timeout=0.5))
            except TimeoutError:
                return None
            return event if "detections" in event else None

        event = wait_until(published_count, 30, 0)
    assert event is not None, "no count event on the socket"
    with live.client() as http:
        body = http.get("/api/v1/cameras/cam1/detections").json()
    assert [d.get("track_id") for d in body["detections"]] == [7, None]
    assert "track_id" not in body["detections"][1] or body["detections"][1]["track_id"] is None
    assert [d.get("track_id") for d in event["detections"]] == [7, None]


def test_zones_and_lines_endpoints(serve) -> None:  # type: ignore[no-untyped-def]
    live: Live = serve(cameras=2)
    with live.client() as http:
        before = http.get("/api/v1/cameras/cam1/zones").json()
        assert before["zones"] == [] and before["frame"] is None
        cam = live.hub.get("cam1")
        assert cam is not None
        snap = CountSnapshot(
            "cam1", 2, 2.0, time.time(), 9, (),
            zones=(ZoneFigure("desk", 2, 3.5, 6.0, (1, 4)),),
            lines=(LineFigure("door", 12, 9, ((4, "in"),)),),
        )  # fmt: skip
        cam.counts.publish(snap)
        zones = http.get("/api/v1/cameras/cam1/zones").json()
        lines = http.get("/api/v1/cameras/cam1/lines").json()
        missing = http.get("/api/v1/cameras/nope/lines")
    assert zones["frame"] == 9 and zones["zones"] == [
        {"zone": "desk", "count": 2, "mean_dwell_s": 3.5, "max_dwell_s": 6.0, "track_ids": [1, 4]}
    ]
    assert lines["lines"] == [
        {"line": "door", "in": 12, "out": 9, "crossings": [{"track_id": 4, "direction": "in"}]}
    ]
    assert missing.status_code == 404
