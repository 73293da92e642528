"""Pages for people: the viewer of an unknown camera is an HTML 404 that links the real cameras, the
API keeps its JSON errors, and every link the README gives after ``make demo`` answers."""

from __future__ import annotations

import re
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path

import httpx
import pytest
from api_support import web_root

from service.api import create_app
from service.api.server import ApiServer
from service.cli.demo import DEMO_CAMERA, DEMO_CAMERA_NAME
from service.config.model import HttpConfig
from service.hub import Hub
from service.types import CameraInfo

README = Path(__file__).resolve().parents[3] / "README.md"
BROWSER_ACCEPT = "text/html,application/xhtml+xml,application/xml;q=0.9,image/avif,image/webp,*/*;q=0.8"


class Links(HTMLParser):
    """The ``href`` of every ``<a>`` and the page's text."""

    def __init__(self) -> None:
        super().__init__()
        self.hrefs: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "a":
            self.hrefs += [v for k, v in attrs if k == "href" and v]

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def parse(html: str) -> Links:
    links = Links()
    links.feed(html)
    return links


def start(token: str | None = None) -> ApiServer:
    config = HttpConfig.model_validate({"port": 0, "token": token})
    hub = Hub([CameraInfo(DEMO_CAMERA, DEMO_CAMERA_NAME, "demo.mp4"), CameraInfo("lobby", "Lobby <1>", "x")])
    server = ApiServer(create_app(hub, None, config, web_root=web_root()), config)
    server.start()
    return server


@pytest.fixture
def server() -> Iterator[ApiServer]:
    srv = start()
    yield srv
    srv.stop(5.0)


def test_viewer_of_an_unknown_camera_is_an_html_404_listing_the_cameras(server: ApiServer) -> None:
    with httpx.Client(base_url=server.url, timeout=10, headers={"Accept": BROWSER_ACCEPT}) as http:
        resp = http.get("/view/cam0")
        assert resp.status_code == 404 and resp.headers["content-type"].startswith("text/html")
        page = parse(resp.text)
        text = " ".join(page.text)
        assert "Camera “cam0” does not exist" in text and "no camera with the id" in text
        assert "Demo room" in text and "Lobby <1>" in text  # names as text, escaped in the markup
        assert "Lobby <1>" not in resp.text and "Lobby &lt;1&gt;" in resp.text
        assert page.hrefs == ["../view/demo", "../view/lobby", "../"]
        for href in page.hrefs:  # every link on it leads to a page that is there
            target = httpx.URL(f"{server.url}/view/cam0").join(href)
            followed = http.get(target)
            assert followed.status_code == 200 and followed.headers["content-type"].startswith("text/html")
        # a malformed id, and a page URL that is not there: HTML 404s too
        bad = http.get("/view/no.such.id")
        assert bad.status_code == 404 and "does not exist" in bad.text and "../view/demo" in bad.text
        other = http.get("/dashboard/old-link")
        assert other.status_code == 404 and other.headers["content-type"].startswith("text/html")
        assert 'href="../"' in other.text


def test_the_api_keeps_json_errors_whatever_the_client_accepts(server: ApiServer) -> None:
    with httpx.Client(base_url=server.url, timeout=10) as http:
        for path in ("/api/v1/cameras/cam0", "/api/v1/cameras/cam0/count", "/api/v1/nope", "/static/nope.js"):
            resp = http.get(path, headers={"Accept": BROWSER_ACCEPT})
            assert resp.status_code == 404 and resp.headers["content-type"] == "application/json", path
            assert resp.json()["error"] in ("unknown_camera", "not_found"), path
        plain = http.get("/view/cam0")  # curl, httpx, fetch(): */*
        assert plain.status_code == 404 and plain.json()["error"] == "unknown_camera"
        prefers_json = http.get("/view/cam0", headers={"Accept": "application/json, text/html;q=0.5"})
        assert prefers_json.json()["error"] == "unknown_camera"


def test_with_a_token_the_camera_list_needs_the_token() -> None:
    srv = start(token="page-token")
    try:
        with httpx.Client(base_url=srv.url, timeout=10, headers={"Accept": BROWSER_ACCEPT}) as http:
            anonymous = http.get("/view/cam0")
            with_token = http.get("/view/cam0", params={"token": "page-token"})
    finally:
        srv.stop(5.0)
    assert anonymous.status_code == 404 and anonymous.headers["content-type"].startswith("text/html")
    assert "view/demo" not in anonymous.text and "Demo room" not in anonymous.text
    assert "needs the API token" in anonymous.text
    assert with_token.status_code == 404 and "../view/demo" in with_token.text


def readme_demo_urls() -> list[str]:
    """The URLs the README's paragraph on ``make demo`` tells a new user to open."""
    text = README.read_text()
    start = text.index("`make demo` prints")
    paragraph = text[start : text.index("\n\n", start)]
    return re.findall(r"`(http://127\.0\.0\.1:8080/[^`\s]*)`", paragraph)


def test_every_link_the_readme_gives_after_make_demo_answers(server: ApiServer) -> None:
    urls = readme_demo_urls()
    assert any(u.endswith(f"/view/{DEMO_CAMERA}") for u in urls), urls  # the live view is among them
    assert not any("cam0" in u for u in urls), urls
    with httpx.Client(timeout=10, headers={"Accept": BROWSER_ACCEPT}) as http:
        for url in urls:
            local = url.replace("http://127.0.0.1:8080", server.url)
            resp = http.get(local)
            assert resp.status_code == 200, (url, resp.status_code, resp.text[:200])
