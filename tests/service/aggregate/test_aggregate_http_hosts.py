"""The aggregator's HTTP endpoint on a live uvicorn server: the same Host/Origin protection as the daemon."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from service.aggregate.config import AggregateConfig
from service.aggregate.http import HttpServer, create_app
from service.aggregate.service import Aggregator

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def served() -> Iterator[tuple[HttpServer, Aggregator]]:
    """An aggregator (a Zenoh peer on loopback, no endpoints) and its HTTP endpoint on a free port."""
    config = AggregateConfig.model_validate(
        {
            "zenoh": {"mode": "peer"},
            "http": {"host": "127.0.0.1", "port": 0, "allowed_hosts": ["agg.site.example"]},
            "groups": {"floor1": {"cameras": ["lobby"]}},
        }
    )
    aggregator = Aggregator(config).start()
    server = HttpServer(create_app(aggregator), config.http.host, config.http.port).start()
    try:
        yield server, aggregator
    finally:
        server.stop()
        aggregator.close()


def test_aggregator_refuses_a_foreign_host_and_serves_its_own(served: tuple[HttpServer, Aggregator]) -> None:
    server, _ = served
    with httpx.Client(base_url=server.url, timeout=10) as http:
        for path in ("/api/v1/totals", "/api/v1/totals/floor1", "/api/v1/health"):
            resp = http.get(path, headers={"Host": f"evil.example:{server.port}"})
            assert resp.status_code == 421, (path, resp.text)
            assert resp.json()["error"] == "host_not_allowed"
        for host in (f"127.0.0.1:{server.port}", "localhost", "agg.site.example"):
            resp = http.get("/api/v1/totals", headers={"Host": host})
            assert resp.status_code == 200, (host, resp.text)
            assert [g["group"] for g in resp.json()["groups"]] == ["floor1"]
        post = http.post("/api/v1/totals", headers={"Origin": "http://evil.example"}, content=b"{}")
        assert post.status_code == 403 and post.json()["error"] == "origin_not_allowed"
