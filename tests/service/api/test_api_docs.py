"""``/docs`` works offline: every file the Swagger UI page names is served by the daemon itself, and
headless Chromium renders the operations with every request off this machine refused."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest
from api_support import Live
from chromium import launch_chromium

from service.api.docs import SWAGGER_UI_DIR

LOOPBACK = {"127.0.0.1", "localhost", "::1", "[::1]"}


def page_urls(html: str) -> list[str]:
    """Every ``src``/``href`` in the page and the ``url`` Swagger UI is given."""
    found = re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", html)
    found += re.findall(r"""\burl:\s*'([^']+)'""", html)
    return found


def test_docs_page_names_only_local_files_and_each_is_served(live: Live) -> None:
    with live.client() as http:
        page = http.get("/docs")
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        urls = page_urls(page.text)
        assert any(u.endswith("swagger-ui-bundle.js") for u in urls), urls
        assert any(u.endswith("swagger-ui.css") for u in urls), urls
        for url in urls:
            parts = urlsplit(url)
            assert not parts.scheme and not parts.netloc and url.startswith("/"), url  # this server
            resp = http.get(url)
            assert resp.status_code == 200, url
        js = http.get("/docs/static/swagger-ui-bundle.js")
        assert "javascript" in js.headers["content-type"]
        assert js.content == (SWAGGER_UI_DIR / "swagger-ui-bundle.js").read_bytes()
        assert "text/css" in http.get("/docs/static/swagger-ui.css").headers["content-type"]
        assert http.get("/docs/oauth2-redirect").status_code == 200
        assert http.get("/docs/static/../app.py").status_code == 404


def test_the_vendored_files_match_their_recorded_checksums_and_carry_the_licence() -> None:
    provenance = (SWAGGER_UI_DIR / "PROVENANCE.md").read_text()
    rows = dict(re.findall(r"\| `([^`]+)` \| `([0-9a-f]{64})` \|", provenance))
    assert {"swagger-ui-bundle.js", "swagger-ui.css", "LICENSE", "NOTICE"} <= set(rows)
    for name, digest in rows.items():
        assert hashlib.sha256((SWAGGER_UI_DIR / name).read_bytes()).hexdigest() == digest, name
    assert "Apache License" in (SWAGGER_UI_DIR / "LICENSE").read_text()
    assert "SmartBear" in (SWAGGER_UI_DIR / "NOTICE").read_text()
    packaged = Path(__file__).resolve().parents[3] / "pyproject.toml"
    assert '"api/swagger_ui/*"' in packaged.read_text()  # in the wheel, not only in the checkout


@pytest.fixture(scope="module")
def chromium() -> Iterator[Any]:
    yield from launch_chromium()


def test_swagger_ui_renders_the_operations_with_the_network_cut_off(live: Live, chromium: Any) -> None:
    context = chromium.new_context()
    refused: list[str] = []
    failed: list[str] = []

    def only_loopback(route: Any) -> None:
        host = urlsplit(route.request.url).hostname or ""
        if route.request.url.startswith("data:") or host in LOOPBACK:
            route.continue_()
        else:
            refused.append(route.request.url)
            route.abort("internetdisconnected")

    context.route("**/*", only_loopback)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda err: errors.append(str(err)))
    page.on("requestfailed", lambda req: failed.append(req.url))
    try:
        page.goto(f"{live.url}/docs")
        page.wait_for_selector(".opblock", timeout=30_000)
        paths = page.locator(".opblock-summary-path").all_inner_texts()
        title = page.locator(".info .title").inner_text()
    finally:
        context.close()
    assert refused == [], refused  # the page asked for nothing outside this machine
    assert failed == [] and errors == [], (failed, errors)
    with live.client() as http:
        operations = [path for path, ops in http.get("/openapi.json").json()["paths"].items() for _ in ops]
    assert "fisheye occupancy" in title
    assert len(paths) == len(operations) and "/api/v1/health" in [p.replace("\u200b", "") for p in paths]
