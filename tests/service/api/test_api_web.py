"""Web page routes over a web root folder (the real pages live in clients/web, owned by the web client)."""

from __future__ import annotations

from pathlib import Path

import httpx

from service.api import create_app
from service.api.server import ApiServer
from service.config.model import HttpConfig
from service.hub import Hub
from service.types import CameraInfo


def test_api_serves_pages_and_static_files_without_traversal(tmp_path: Path) -> None:
    root = tmp_path / "web"
    root.mkdir()
    (root / "index.html").write_text("<h1>dashboard</h1>")
    (root / "view.html").write_text("<video></video>")
    (root / "app.js").write_text("export const x = 1;")
    (tmp_path / "secret.txt").write_text("do not serve")
    config = HttpConfig.model_validate({"port": 0})
    hub = Hub([CameraInfo("cam0", "Cam", "file.mp4")])
    with (
        ApiServer(create_app(hub, None, config, web_root=root), config) as server,
        httpx.Client(base_url=server.url, timeout=5) as http,
    ):
        assert http.get("/").text == "<h1>dashboard</h1>"
        assert http.get("/view/cam0").text == "<video></video>"
        assert http.get("/view/nope").status_code == 404
        js = http.get("/static/app.js")
        assert js.status_code == 200 and "javascript" in js.headers["content-type"]
        for sneaky in ("/static/../secret.txt", "/static/%2e%2e/secret.txt", "/static/..%2fsecret.txt"):
            resp = http.get(sneaky)
            assert resp.status_code == 404 and "do not serve" not in resp.text, sneaky
        assert "/static" not in str(http.get("/openapi.json").json()["paths"])


def test_api_without_web_root_pages_are_404_json() -> None:
    config = HttpConfig.model_validate({"port": 0})
    hub = Hub([CameraInfo("cam0", "Cam", "file.mp4")])
    with ApiServer(create_app(hub, None, config), config) as server:
        resp = httpx.get(f"{server.url}/", timeout=5)
        static = httpx.get(f"{server.url}/static/app.js", timeout=5)
    assert resp.status_code == 404 and resp.json()["error"] == "not_found"
    assert static.status_code == 404


def test_api_serves_the_real_web_pages_and_their_assets() -> None:
    import re

    root = Path(__file__).resolve().parents[3] / "clients" / "web"
    config = HttpConfig.model_validate({"port": 0})
    hub = Hub([CameraInfo("cam0", "Cam", "file.mp4")])
    with (
        ApiServer(create_app(hub, None, config, web_root=root), config) as server,
        httpx.Client(base_url=server.url, timeout=5) as http,
    ):
        for page, name in (("/", "index.html"), ("/view/cam0", "view.html")):
            resp = http.get(page)
            assert resp.status_code == 200 and resp.text == (root / name).read_text(), page
            assets = re.findall(r'(?:src|href)="((?:\.\./)?static/[^"]+)"', resp.text)
            assert assets, page
            for asset in assets:
                url = httpx.URL(f"{server.url}{page}").join(asset)
                assert http.get(url).status_code == 200, (page, asset)
