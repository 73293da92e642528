"""The aggregator's HTTP endpoint: ``GET /api/v1/totals``, ``/api/v1/totals/{group}``, ``/api/v1/health``."""

from __future__ import annotations

import time

import uvicorn
from fastapi import FastAPI
from fastapi.responses import JSONResponse

from service.aggregate.service import Aggregator
from service.api.hosts import HostGuardMiddleware, HostPolicy
from service.api.server import ServerThread
from service.types import SCHEMA_VERSION, iso_utc


def create_app(aggregator: Aggregator) -> FastAPI:
    """A FastAPI app reading ``aggregator`` (totals are computed per request: always current).

    Requests for a ``Host`` that is not one of the server's names (DNS rebinding) are refused, as on
    the daemon (:mod:`service.api.hosts`; ``http.allowed_hosts``).
    """
    app = FastAPI(title="occupancy aggregate", version="1", docs_url="/docs")
    http = aggregator.config.http
    app.add_middleware(
        HostGuardMiddleware,
        policy=HostPolicy.build(
            bind_host=http.host, allowed_hosts=http.allowed_hosts, allowed_origins=http.allowed_origins
        ),
    )

    @app.get("/api/v1/health")
    def health() -> dict[str, object]:
        return {"status": "ok", "zenoh_connected": aggregator.connected}

    @app.get("/api/v1/totals")
    def totals() -> dict[str, object]:
        """Every group's total: ``{"v", "timestamp", "groups": [group documents]}``."""
        return {
            "v": SCHEMA_VERSION,
            "timestamp": iso_utc(time.time()),
            "groups": list(aggregator.totals().values()),
        }

    @app.get("/api/v1/totals/{group}", response_model=None)
    def total(group: str) -> dict[str, object] | JSONResponse:
        """One group's total document; 404 with a reason for an unknown group."""
        doc = aggregator.total(group)
        if doc is None:
            known = ", ".join(aggregator.config.groups)
            return JSONResponse(
                status_code=404,
                content={"error": "unknown_group", "detail": f"no group {group!r}; groups: {known}"},
            )
        return doc

    return app


class HttpServer(ServerThread):
    """uvicorn in a thread of its own (no signal handlers: the CLI owns signals)."""

    def __init__(self, app: FastAPI, host: str, port: int) -> None:
        config = uvicorn.Config(
            app, host=host, port=port, log_level="warning", access_log=False, lifespan="off"
        )
        super().__init__(config, name="aggregate-http", backlog=64)
