"""``/docs``: the Swagger UI page over ``/openapi.json``, with its JS/CSS served by the daemon.

FastAPI's own ``/docs`` page loads Swagger UI from a CDN, so it stays blank on an edge box without
internet. Here the files come from ``swagger_ui/`` in this package (``swagger-ui-dist`` from npm,
Apache-2.0; ``swagger_ui/PROVENANCE.md`` has the version and checksums), mounted at
``/docs/static``. The page, the files and ``/openapi.json`` need no token: they describe the API
and hold no data. ReDoc is not served.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

SWAGGER_UI_DIR = Path(__file__).resolve().parent / "swagger_ui"
"""The vendored Swagger UI files (``swagger-ui-bundle.js``, ``swagger-ui.css``, licence)."""

DOCS_URL = "/docs"
ASSETS_URL = "/docs/static"
OAUTH2_REDIRECT_URL = "/docs/oauth2-redirect"

SWAGGER_UI_PARAMETERS: dict[str, object] = {
    "validatorUrl": None,  # no badge image fetched from validator.swagger.io
}


def install_docs(app: FastAPI, openapi_url: str = "/openapi.json") -> None:
    """Serve ``/docs`` (and its OAuth2 redirect page) with the assets under ``/docs/static``.

    Create ``app`` with ``docs_url=None`` so that FastAPI's CDN page is not added as well.
    """
    app.mount(ASSETS_URL, StaticFiles(directory=SWAGGER_UI_DIR), name="swagger-ui")

    @app.get(DOCS_URL, include_in_schema=False)
    async def swagger_ui(request: Request) -> HTMLResponse:
        """The Swagger UI page; every URL in it is this server's (``root_path`` behind a proxy)."""
        root = str(request.scope.get("root_path", "")).rstrip("/")
        return get_swagger_ui_html(
            openapi_url=f"{root}{openapi_url}",
            title=f"{app.title} - API",
            swagger_js_url=f"{root}{ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=f"{root}{ASSETS_URL}/favicon-32x32.png",
            oauth2_redirect_url=f"{root}{OAUTH2_REDIRECT_URL}",
            swagger_ui_parameters=SWAGGER_UI_PARAMETERS,
        )

    @app.get(OAUTH2_REDIRECT_URL, include_in_schema=False)
    async def swagger_ui_redirect() -> HTMLResponse:
        """Swagger UI's OAuth2 redirect page (self-contained; the API itself uses a bearer token)."""
        return get_swagger_ui_oauth2_redirect_html()
