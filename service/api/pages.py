"""Error pages for people: a browser that navigates to a page URL gets HTML, not the JSON error.

A request is a browser navigation when its ``Accept`` header prefers ``text/html`` to JSON (browsers
send ``text/html,...,*/*;q=0.8``; ``curl``, ``httpx`` and ``fetch()`` send ``*/*`` or JSON). Only
page URLs get HTML: ``/api/...``, ``/metrics``, ``/openapi.json``, ``/docs/static/...`` and
``/static/...`` keep the JSON error whatever the client accepts, so API clients see one shape.

``/view/{id}`` for an unknown camera is a 404 page that says the camera does not exist and links
the cameras that do (only when the request may see them: with a token configured, the list needs
``?token=``). Links are relative to the page, so they also work behind a proxy that adds a prefix.
"""

from __future__ import annotations

import html
from typing import TYPE_CHECKING, Protocol
from urllib.parse import quote

from fastapi.responses import HTMLResponse
from starlette.requests import Request

from service.api.auth import token_ok

if TYPE_CHECKING:
    from pydantic import SecretStr

    from service.hub import Hub


class PageContext(Protocol):
    """What the pages read of the API's context (``ApiContext``), named here rather than imported: the
    context imports the errors, which import this module, so an import would close a cycle."""

    @property
    def token(self) -> SecretStr | None: ...

    @property
    def hub(self) -> Hub: ...


_JSON_ONLY_PREFIXES = ("/api/", "/static/", "/docs/static/")
_JSON_ONLY_PATHS = ("/api", "/metrics", "/openapi.json")


def _quality(accept: str, media: str) -> float:
    """The ``q`` the ``Accept`` header gives ``media`` itself (not through wildcards); 0 if absent."""
    best = 0.0
    for part in accept.split(","):
        fields = [f.strip() for f in part.split(";")]
        if fields[0].lower() != media:
            continue
        q = 1.0
        for param in fields[1:]:
            name, _, value = param.partition("=")
            if name.strip().lower() == "q":
                try:
                    q = float(value)
                except ValueError:
                    q = 0.0
        best = max(best, q)
    return best


def wants_html(request: Request) -> bool:
    """Whether the request names ``text/html`` at least as high as JSON (a browser navigation)."""
    accept = request.headers.get("accept", "")
    html_q = max(_quality(accept, "text/html"), _quality(accept, "application/xhtml+xml"))
    return html_q > 0 and html_q >= _quality(accept, "application/json")


def is_page_path(path: str) -> bool:
    """Whether an error at ``path`` may be an HTML page (not the API, metrics or static files)."""
    return not (path in _JSON_ONLY_PATHS or path.startswith(_JSON_ONLY_PREFIXES))


def _to_root(path: str) -> str:
    """The relative link from ``path`` to the site's root: ``/view/x`` -> ``../``, ``/x`` -> ``./``."""
    depth = max(0, len(path.split("/")) - 2)
    return "../" * depth if depth else "./"


_STYLE = """
:root { color-scheme: dark; }
body { margin: 0; background: #0d1117; color: #e6edf3;
       font: 16px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; }
main { max-width: 40rem; margin: 0 auto; padding: 2rem 1.25rem; }
h1 { font-size: 1.6rem; margin: 0 0 0.75rem; }
a { color: #4fc3f7; }
code { background: #1f2630; padding: 0.1em 0.35em; border-radius: 6px; overflow-wrap: anywhere; }
ul { padding-left: 1.2rem; } li { margin: 0.35rem 0; }
.muted { color: #9aa4b2; }
"""


def _page(title: str, body: str, status: int) -> HTMLResponse:
    doc = (
        '<!doctype html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)} · Occupancy</title>\n"
        f'<link rel="icon" href="data:,">\n<style>{_STYLE}</style>\n</head>\n'
        f"<body>\n<main>\n{body}\n</main>\n</body>\n</html>\n"
    )
    return HTMLResponse(doc, status_code=status, headers={"Cache-Control": "no-store"})


def _camera_list(request: Request, ctx: PageContext, root: str) -> str:
    if ctx.token is not None and not token_ok(ctx.token, request):
        return (
            "<p>The list of cameras needs the API token: open the "
            f'<a href="{root}">dashboard</a>, which asks for it.</p>'
        )
    cams = ctx.hub.cameras()
    if not cams:
        return "<p>This daemon has no cameras configured.</p>"
    items = "\n".join(
        f'<li><a href="{root}view/{quote(cam.info.id, safe="")}" data-camera="{html.escape(cam.info.id)}">'
        f"{html.escape(cam.info.name or cam.info.id)}</a> "
        f'<span class="muted"><code>{html.escape(cam.info.id)}</code></span></li>'
        for cam in cams
    )
    return f"<h2>Cameras on this daemon</h2>\n<ul>\n{items}\n</ul>"


def unknown_camera_page(request: Request, ctx: PageContext, camera: str) -> HTMLResponse:
    """404: no camera ``camera``; the known cameras linked, and the dashboard."""
    root = _to_root(request.url.path)
    shown = html.escape(camera[:64])
    body = (
        f"<h1>Camera “{shown}” does not exist</h1>\n"
        f"<p>This daemon has no camera with the id <code>{shown}</code>, so there is no live view "
        "for it. Camera ids are case-sensitive.</p>\n"
        f"{_camera_list(request, ctx, root)}\n"
        f'<p><a href="{root}">Back to the dashboard</a></p>'
    )
    return _page("Camera not found", body, 404)


def error_page(request: Request, status: int, detail: str) -> HTMLResponse:
    """Any other error on a page URL: the status, the reason and a link to the dashboard."""
    root = _to_root(request.url.path)
    title = "Page not found" if status == 404 else f"Error {status}"
    body = (
        f"<h1>{html.escape(title)}</h1>\n"
        f"<p>{html.escape(detail or 'No page here.')}</p>\n"
        f'<p><a href="{root}">Go to the dashboard</a></p>'
    )
    return _page(title, body, status)


def html_error(request: Request, status: int, code: str, detail: str) -> HTMLResponse | None:
    """The HTML page for an error answer to a browser navigation to a page URL; None: answer JSON.

    Only 404s become pages (401 stays JSON with its ``WWW-Authenticate`` challenge); an unknown or
    malformed camera id under ``/view/`` gets :func:`unknown_camera_page`.
    """
    path = route_path(request)
    if status != 404 or not is_page_path(path) or not wants_html(request):
        return None
    ctx: PageContext | None = getattr(request.app.state, "api", None)
    camera = request.path_params.get("camera_id")
    if ctx is not None and path.startswith("/view/") and (camera is not None or code == "unknown_camera"):
        return unknown_camera_page(request, ctx, str(camera if camera is not None else path[6:]))
    return error_page(request, status, detail)


def route_path(request: Request) -> str:
    """The request's path inside the app (without the ``root_path`` a proxy put before it).

    Inside a mount (``/static``) ``root_path`` also holds the mount's prefix; ``app_root_path`` is
    the app's own.
    """
    scope = request.scope
    path = request.url.path
    root = str(scope.get("app_root_path", scope.get("root_path", ""))).rstrip("/")
    if root and path.startswith(root):
        return path[len(root) :] or "/"
    return path
