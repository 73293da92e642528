"""The zone and line history queryables on loopback (real sessions, scouting off) over a real SQLite
history store: ranges, limits, wildcards, the same documents as the HTTP routes, error replies."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import zenoh
from figure_history import T0, figure_store
from polling import wait_until
from zenoh_support import free_port, open_session, queryable_matched

from service.api import create_app
from service.api.server import ApiServer
from service.config.model import HttpConfig, ZenohConfig
from service.hub import Hub
from service.publishers.zenoh import QUERYABLES, ZenohPublisher
from service.store import HistoryStore
from service.types import CameraInfo

pytestmark = pytest.mark.timeout(60)


def _hub() -> Hub:
    return Hub([CameraInfo("lobby", "Lobby", "x", zones=("desk", "sofa"), lines=("door",))])


@pytest.fixture
def store(tmp_path: Path) -> Iterator[HistoryStore]:
    history = figure_store(tmp_path)
    yield history
    history.close()


class Asker:
    """A peer session querying the publisher; ``ask`` returns every reply to one query."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session

    def ask(self, selector: str) -> list[zenoh.Reply]:
        return list(self.session.get(selector, timeout=3))

    def one(self, selector: str) -> zenoh.Reply:
        replies = self.ask(selector)
        assert len(replies) == 1, (selector, replies)
        return replies[0]

    def ok(self, selector: str) -> dict[str, object]:
        reply = self.one(selector)
        assert reply.ok is not None, (selector, reply.err and reply.err.payload.to_bytes())
        assert str(reply.ok.encoding) == "application/json"
        doc: dict[str, object] = json.loads(reply.ok.payload.to_bytes())
        return doc

    def err(self, selector: str) -> dict[str, str]:
        reply = self.one(selector)
        assert reply.err is not None, selector
        doc: dict[str, str] = json.loads(reply.err.payload.to_bytes())
        return doc


def _serve(hub: Hub, history: HistoryStore | None) -> Iterator[Asker]:
    port = free_port()
    cfg = ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], publish_video=False)
    with ZenohPublisher(hub, cfg, history) as pub:
        querier = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
        try:
            assert wait_until(lambda: pub.connected, 10)
            keys = [
                f"occupancy/{camera}/{kind.replace('*', 'any')}"
                for camera in hub.ids()
                for kind in QUERYABLES
            ]
            assert queryable_matched(querier, *keys), "the queryables never reached the querier"
            yield Asker(querier)
        finally:
            querier.close()


@pytest.fixture
def zenoh_peer(store: HistoryStore) -> Iterator[Asker]:
    yield from _serve(_hub(), store)


def test_zone_history_queryable_returns_the_visits_of_the_range_with_a_summary(zenoh_peer: Asker) -> None:
    doc = zenoh_peer.ok(f"occupancy/lobby/zones/desk/history?since={T0};until={T0 + 60}")
    assert doc["v"] == 1 and doc["camera"] == "lobby" and doc["zone"] == "desk"
    assert doc["since"] == "2026-01-01T12:00:00.000Z" and doc["until"] == "2026-01-01T12:01:00.000Z"
    assert doc["summary"] == {"visits": 3, "mean_dwell_s": 6.0, "max_dwell_s": 10.0}
    assert doc["truncated"] is False
    assert doc["visits"][0] == {  # type: ignore[index]
        "track_id": 1,
        "entered_at": "2026-01-01T12:00:00.000Z",
        "left_at": "2026-01-01T12:00:10.000Z",
        "dwell_s": 10.0,
    }
    rows = [(v["track_id"], v["entered_at"][11:19], v["dwell_s"]) for v in doc["visits"]]  # type: ignore[attr-defined]
    assert rows == [(1, "12:00:00", 10.0), (2, "12:00:04", 6.0), (3, "12:00:28", 2.0)]
    first = zenoh_peer.ok(f"occupancy/lobby/zones/desk/history?since={T0};until={T0 + 60};limit=1")
    assert [v["track_id"] for v in first["visits"]] == [1]  # type: ignore[attr-defined]
    assert first["truncated"] is True and first["summary"]["visits"] == 3  # type: ignore[index]
    later = zenoh_peer.ok("occupancy/lobby/zones/desk/history?since=2026-01-01T12:00:11Z;until=2026-01-01T12:01:00Z")  # fmt: skip
    assert [v["track_id"] for v in later["visits"]] == [3]  # type: ignore[attr-defined]
    assert later["summary"] == {"visits": 1, "mean_dwell_s": 2.0, "max_dwell_s": 2.0}


def test_line_history_queryable_returns_the_crossings_and_in_out_of_the_range(zenoh_peer: Asker) -> None:
    doc = zenoh_peer.ok(f"occupancy/lobby/lines/door/history?since={T0};until={T0 + 10}")
    assert doc["v"] == 1 and doc["camera"] == "lobby" and doc["line"] == "door"
    assert doc["summary"] == {"in": 2, "out": 1} and doc["truncated"] is False
    assert doc["crossings"] == [
        {"track_id": 1, "direction": "in", "timestamp": "2026-01-01T12:00:05.000Z"},
        {"track_id": 2, "direction": "in", "timestamp": "2026-01-01T12:00:06.250Z"},
        {"track_id": 3, "direction": "out", "timestamp": "2026-01-01T12:00:06.250Z"},
    ]
    whole = zenoh_peer.ok(f"occupancy/lobby/lines/door/history?since={T0};until={T0 + 60};limit=2")
    assert whole["summary"] == {"in": 2, "out": 2} and whole["truncated"] is True
    assert len(whole["crossings"]) == 2  # type: ignore[arg-type]


def test_a_wildcard_query_gets_one_reply_per_configured_zone(zenoh_peer: Asker) -> None:
    replies = zenoh_peer.ask(f"occupancy/lobby/zones/*/history?since={T0};until={T0 + 60}")
    assert all(r.ok is not None for r in replies)
    docs = {str(r.ok.key_expr): json.loads(r.ok.payload.to_bytes()) for r in replies}  # type: ignore[union-attr]
    assert set(docs) == {"occupancy/lobby/zones/desk/history", "occupancy/lobby/zones/sofa/history"}
    assert docs["occupancy/lobby/zones/desk/history"]["summary"]["visits"] == 3
    assert docs["occupancy/lobby/zones/sofa/history"]["visits"] == []


def test_the_documents_are_the_http_routes_documents(store: HistoryStore, zenoh_peer: Asker) -> None:
    config = HttpConfig(host="127.0.0.1", port=0)
    server = ApiServer(create_app(_hub(), store, config), config)
    server.start()
    try:
        with httpx.Client(base_url=server.url, timeout=10) as http:
            for path in ("zones/desk/history", "lines/door/history", "zones/sofa/history"):
                params = {"since": str(T0), "until": str(T0 + 60), "limit": "2"}
                over_http = http.get(f"/api/v1/cameras/lobby/{path}", params=params)
                assert over_http.status_code == 200
                over_zenoh = zenoh_peer.ok(f"occupancy/lobby/{path}?" + ";".join(f"{k}={v}" for k, v in params.items()))  # fmt: skip
                assert over_zenoh == over_http.json(), path
    finally:
        server.stop(2.0)


@pytest.mark.parametrize(
    ("selector", "code", "word"),
    [
        ("occupancy/lobby/zones/desk/history?since=yesterday", "bad_parameter", "since"),
        ("occupancy/lobby/lines/door/history?since=yesterday", "bad_parameter", "since"),
        (f"occupancy/lobby/zones/desk/history?since={T0 + 5};until={T0}", "bad_parameter", "before"),
        ("occupancy/lobby/lines/door/history?limit=0", "bad_parameter", "limit"),
        ("occupancy/lobby/zones/desk/history?step=60", "bad_parameter", "unknown"),  # no buckets here
        ("occupancy/lobby/zones/kitchen/history", "unknown_zone", "kitchen"),
        ("occupancy/lobby/lines/desk/history", "unknown_line", "desk"),  # a zone's id is not a line's
    ],
)
def test_bad_queries_get_an_error_reply_with_a_reason(zenoh_peer: Asker, selector: str, code: str, word: str) -> None:  # fmt: skip
    err = zenoh_peer.err(selector)
    assert err["v"] == 1 and err["error"] == code and word in err["detail"], err


def test_without_a_store_the_zone_and_line_queryables_say_so() -> None:
    for asker in _serve(_hub(), None):
        for selector in ("occupancy/lobby/zones/desk/history", "occupancy/lobby/lines/door/history"):
            assert asker.err(selector)["error"] == "history_unavailable", selector
        assert asker.err("occupancy/lobby/lines/gone/history")["error"] == "unknown_line"  # checked first
