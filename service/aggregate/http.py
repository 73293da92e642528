"""The aggregator's HTTP endpoint: ``GET /api/v1/totals``, ``/api/v1/totals/{group}``, ``/api/v1/health``."""

from __future__ import annotations

import socket
import threading
import time

import uvicorn
from fastapi import FastAPI
from fastapi.responses import JSONResponse

from service.aggregate.service import Aggregator
from service.api.hosts import HostGuardMiddleware, HostPolicy
from service.errors import OccupancyError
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


class HttpServer:
    """uvicorn in a thread of its own (no signal handlers: the CLI owns signals)."""

    def __init__(self, app: FastAPI, host: str, port: int) -> None:
        self.host, self.port = host, port
        self._server = uvicorn.Server(
            uvicorn.Config(app, host=host, port=port, log_level="warning", access_log=False, lifespan="off")
        )
        self._thread: threading.Thread | None = None

    def start(self, timeout: float = 10.0) -> HttpServer:
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as err:
            sock.close()
            raise OccupancyError(f"HTTP: cannot listen on {self.host}:{self.port}: {err}") from err
        sock.listen(64)
        self.port = sock.getsockname()[1]
        self._thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [sock]}, name="aggregate-http", daemon=True
        )
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise OccupancyError("HTTP: the server did not start")
            time.sleep(0.01)
        return self

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "", "::") else self.host
        return f"http://{host}:{self.port}"

    def stop(self, timeout: float = 2.0) -> None:
        if self._thread is None:
            return
        self._server.should_exit = True
        self._thread.join(timeout)
        if self._thread.is_alive():
            self._server.force_exit = True
            self._thread.join(1.0)
        self._thread = None
