"""Zone and line figures on the events WebSocket (real uvicorn, the real hub): a ``zones`` and a
``lines`` message per pass of a camera with zones or lines, the latest ones on connect, and none for
a camera without."""

from __future__ import annotations

import json
import time
from typing import Any

from api_support import Live
from websockets.sync.client import connect

from service.types import CountSnapshot, LineFigure, ZoneFigure


def _snapshot(frame: int, inside: int, total_in: int) -> CountSnapshot:
    return CountSnapshot(
        "cam1", inside, float(inside), time.time(), frame, (),
        zones=(ZoneFigure("desk", inside, 3.5, 6.0, tuple(range(1, inside + 1))),),
        lines=(LineFigure("door", total_in, 9, ((4, "in"),)),),
    )  # fmt: skip


def _read_until(ws: Any, done: Any, timeout: float = 20.0) -> list[dict[str, Any]]:
    """Messages until ``done(message)`` is true (that one included) or ``timeout``."""
    seen: list[dict[str, Any]] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            seen.append(json.loads(ws.recv(timeout=max(0.1, deadline - time.monotonic()))))
        except TimeoutError:
            break
        if done(seen[-1]):
            break
    return seen


def test_events_carry_zones_and_lines_on_connect_and_per_pass(serve) -> None:  # type: ignore[no-untyped-def]
    live: Live = serve(cameras=2)  # cam1 stays silent: only the snapshots published here
    cam = live.hub.get("cam1")
    assert cam is not None
    cam.counts.publish(_snapshot(5, 2, 12))
    url = f"{live.ws_url}/api/v1/cameras/cam1/events"
    with connect(url, origin=live.url) as ws:  # type: ignore[arg-type]
        first = _read_until(ws, lambda m: m["type"] == "lines")
        cam.counts.publish(_snapshot(6, 3, 13))
        later = _read_until(ws, lambda m: m["type"] == "lines" and m["frame"] == 6)
    kinds = [m["type"] for m in first]
    assert kinds[-3:] == ["count", "zones", "lines"], kinds
    zones, lines = first[-2], first[-1]
    assert zones == {
        "type": "zones", "v": 1, "camera": "cam1", "timestamp": zones["timestamp"], "frame": 5,
        "zones": [{"zone": "desk", "count": 2, "mean_dwell_s": 3.5, "max_dwell_s": 6.0, "track_ids": [1, 2]}],
    }  # fmt: skip
    assert lines["frame"] == 5 and lines["lines"] == [
        {"line": "door", "in": 12, "out": 9, "crossings": [{"track_id": 4, "direction": "in"}]}
    ]
    with live.client() as http:  # the same documents as the routes, plus the type
        rest = http.get("/api/v1/cameras/cam1/lines").json()
    assert {k: v for k, v in later[-1].items() if k != "type"} == {**rest, "frame": 6}
    now = {m["type"]: m for m in later if m.get("frame") == 6}
    assert now["zones"]["zones"][0]["count"] == 3 and now["lines"]["lines"][0]["in"] == 13


def test_events_of_a_camera_without_zones_or_lines_carry_none(serve) -> None:  # type: ignore[no-untyped-def]
    live: Live = serve(cameras=2)
    cam = live.hub.get("cam1")
    assert cam is not None
    cam.counts.publish(CountSnapshot("cam1", 1, 1.0, time.time(), 5))
    with connect(f"{live.ws_url}/api/v1/cameras/cam1/events", origin=live.url) as ws:  # type: ignore[arg-type]
        first = _read_until(ws, lambda m: m["type"] == "count")
        cam.counts.publish(CountSnapshot("cam1", 1, 1.0, time.time(), 6))
        cam.counts.publish(CountSnapshot("cam1", 1, 1.0, time.time(), 7))
        later = _read_until(ws, lambda m: m["type"] == "count" and m["frame"] == 7)
    assert [m["frame"] for m in first + later if m["type"] == "count"][-1] == 7
    assert not [m for m in first + later if m["type"] in ("zones", "lines")]
