"""The number the pages show big is the number burned into the video: the smoothed count, rounded;
the raw count is beside it, labelled. Real pages in headless Chromium against a real uvicorn server
whose hub holds a count whose raw and smoothed values differ (12 and 8.6)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from clients_support import PHONE, WEB_ROOT, wait_until

from service.api import create_app
from service.api.server import ApiServer
from service.config.model import HttpConfig
from service.hub import Hub
from service.types import CameraInfo, CameraState, CameraStatus, CountSnapshot, people_count

RAW, SMOOTHED = 12, 8.6


@pytest.fixture
def server() -> Iterator[ApiServer]:
    hub = Hub([CameraInfo("cam0", "Hall", "x")])
    cam = hub.get("cam0")
    assert cam is not None
    cam.status.publish(CameraStatus("cam0", CameraState.STREAMING, time.time()))
    cam.counts.publish(CountSnapshot("cam0", RAW, SMOOTHED, time.time(), 42))
    config = HttpConfig.model_validate({"port": 0})
    srv = ApiServer(create_app(hub, None, config, web_root=WEB_ROOT), config)
    srv.start()
    yield srv
    srv.stop(5.0)


def read(page: Any, selector: str) -> str:
    return str(page.evaluate(f"document.querySelector('{selector}')?.textContent ?? ''")).strip()


@pytest.mark.parametrize("path", ["/", "/view/cam0"])
def test_pages_show_the_smoothed_count_rounded_big_and_the_raw_count_labelled(
    path: str, browser: Any, server: ApiServer
) -> None:
    expected = str(people_count(SMOOTHED))  # "9": what the video's label says for this count
    context = browser.new_context(**PHONE)
    try:
        page = context.new_page()
        page.goto(f"{server.url}{path}")
        shown = wait_until(lambda: read(page, "[data-count-for=cam0]") == expected, 15)
        big, raw = read(page, "[data-count-for=cam0]"), read(page, "[data-raw-for=cam0]")
        label = str(page.evaluate("document.querySelector('[data-raw-for=cam0]').parentElement.textContent"))
        total = read(page, "[data-total]") if path == "/" else expected
    finally:
        context.close()
    assert shown, (big, raw)
    assert big == expected and raw == str(RAW)
    assert label.strip().startswith("raw")
    assert total == expected  # the building total sums the same numbers
