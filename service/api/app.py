"""``create_app``: the FastAPI application over a hub, a history reader and the HTTP config."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles

from service.api.context import ApiContext
from service.api.deps import Authorized
from service.api.docs import install_docs
from service.api.errors import install_error_handlers
from service.api.hosts import HostGuardMiddleware, HostPolicy
from service.api.limits import BodyLimitMiddleware
from service.api.methods import MethodsMiddleware
from service.api.routes import (
    adaptation,
    analytics,
    analytics_history,
    cameras,
    health,
    hls,
    media,
    prometheus,
    streams,
    web,
)
from service.api.routes import history as history_routes
from service.config.load import resolve_token
from service.config.model import HlsConfig, HttpConfig
from service.hub import Hub
from service.types import HistoryReader

API_VERSION = "1.0.0"

DESCRIPTION = """Live people counts from overhead fisheye cameras, their history, snapshots and the
annotated H.264 stream (WebSocket, fragmented MP4 for Media Source Extensions; see docs/API.md).

When a token is configured, send `Authorization: Bearer <token>` or `?token=<token>` (browsers).
Errors are JSON: `{"error": code, "detail": reason}`."""


def create_app(
    hub: Hub,
    history: HistoryReader | None,
    config: HttpConfig,
    *,
    web_root: Path | None = None,
    jpeg_quality: int = 80,
    hls_config: HlsConfig | None = None,
) -> FastAPI:
    """The API over ``hub`` (live state) and ``history`` (``None``: history answers 503).

    ``web_root`` is the folder with ``index.html``/``view.html`` and static files (``clients/web``);
    pages are served only when it exists. ``hls_config``: segment length and window of the HLS routes
    (the defaults when ``None``; ``enabled`` false: they answer 404).
    """
    ctx = ApiContext(
        hub=hub,
        history=history,
        config=config,
        token=resolve_token(config),
        web_root=web_root if web_root is not None and web_root.is_dir() else None,
        jpeg_quality=jpeg_quality,
        hls_config=hls_config or HlsConfig(),
    )

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        ctx.bind(asyncio.get_running_loop())
        try:
            yield
        finally:
            ctx.unbind()

    app = FastAPI(
        title="fisheye occupancy",
        version=API_VERSION,
        description=DESCRIPTION,
        lifespan=lifespan,
        openapi_url="/openapi.json",
        docs_url=None,  # install_docs: the Swagger UI page with its files served here, not from a CDN
        redoc_url=None,
    )
    app.state.api = ctx
    install_error_handlers(app)
    install_docs(app)

    # Without a token the routes are open and the OpenAPI document declares no security scheme.
    auth = [Authorized] if ctx.token is not None else []
    app.include_router(health.router, dependencies=[] if config.open_health else auth)
    app.include_router(cameras.router, dependencies=auth)
    app.include_router(analytics.router, dependencies=auth)  # zones and lines
    app.include_router(history_routes.router, dependencies=auth)
    app.include_router(analytics_history.router, dependencies=auth)  # zone visits, line crossings
    app.include_router(adaptation.router, dependencies=auth)
    app.include_router(media.router, dependencies=auth)
    app.include_router(hls.router, dependencies=auth)  # ?token= too: native players set no headers
    app.include_router(streams.router)  # WebSockets check the token themselves (close 1008)
    app.include_router(prometheus.router, dependencies=[] if config.open_metrics else auth)
    app.include_router(web.router)
    if ctx.web_root is not None:
        app.mount("/static", StaticFiles(directory=ctx.web_root), name="static")

    # Inside CORS (which answers preflights first): HEAD through the GET routes, OPTIONS with Allow.
    app.add_middleware(MethodsMiddleware)
    if config.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=config.cors_origins,
            allow_methods=["GET"],
            allow_headers=["Authorization"],
            max_age=600,
        )
    app.add_middleware(BodyLimitMiddleware, max_bytes=config.max_body_bytes)
    # Outermost (added last): a request for another Host (DNS rebinding) or a WebSocket or
    # state-changing request from a foreign page is refused before anything else sees it.
    app.add_middleware(HostGuardMiddleware, policy=host_policy(config))
    return app


def host_policy(config: HttpConfig) -> HostPolicy:
    """The ``Host``/``Origin`` policy of a server with this HTTP config (see :mod:`service.api.hosts`)."""
    return HostPolicy.build(
        bind_host=config.host,
        allowed_hosts=config.allowed_hosts,
        allowed_origins=config.allowed_origins,
        cors_origins=config.cors_origins,
    )
