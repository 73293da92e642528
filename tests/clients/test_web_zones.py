"""The dashboard's zone and line figures, in real headless Chromium against a real daemon whose
config gives camera ``cam0`` a zone (the whole 320x320 frame) and a counting line (across the
middle); camera ``lobby`` has neither, so its card shows no zone or line block."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from clients_support import PHONE, wait_until

ANALYTICS = {
    "cam0": {
        "zones": [
            {"id": "hall-floor", "type": "polygon", "points": [[0, 0], [319, 0], [319, 319], [0, 319]]}
        ],
        "lines": [{"id": "front-door", "points": [[160, 0], [160, 319]], "in_side": "left"}],
    }
}

CARD = "document.querySelector('[data-camera=\"{camera}\"]')"
READ = """(() => {
  const card = %s;
  if (!card) return null;
  const zones = card.querySelector('[data-zones-for]');
  const lines = card.querySelector('[data-lines-for]');
  const text = (el, sel) => el && el.querySelector(sel) ? el.querySelector(sel).textContent.trim() : null;
  const zone = zones && zones.querySelector('[data-zone]');
  const line = lines && lines.querySelector('[data-line]');
  return {
    zonesHidden: !zones || zones.hidden || getComputedStyle(zones).display === 'none',
    linesHidden: !lines || lines.hidden || getComputedStyle(lines).display === 'none',
    zoneRows: zones ? zones.querySelectorAll('[data-zone]').length : 0,
    lineRows: lines ? lines.querySelectorAll('[data-line]').length : 0,
    zoneName: text(zone, '.figure-name'),
    zoneCount: text(zone, '[data-zone-count]'),
    zoneMean: text(zone, '[data-zone-mean]'),
    zoneMax: text(zone, '[data-zone-max]'),
    lineName: text(line, '.figure-name'),
    lineIn: text(line, '[data-line-in]'),
    lineOut: text(line, '[data-line-out]'),
  };
})()"""


def read_card(page: Any, camera: str) -> dict[str, Any] | None:
    result = page.evaluate(READ % CARD.format(camera=camera))
    return result if isinstance(result, dict) else None


def is_number(text: Any) -> bool:
    return isinstance(text, str) and text.isdigit()


def test_dashboard_shows_zone_and_line_figures_only_on_cameras_that_have_them(
    browser: Any, daemons: Any, artifacts: Path
) -> None:
    daemon = daemons.start(cameras=("cam0", "lobby"), analytics=ANALYTICS)
    context = browser.new_context(**PHONE)
    errors: list[str] = []
    try:
        page = context.new_page()
        page.on("pageerror", lambda err: errors.append(str(err)))
        page.goto(f"http://127.0.0.1:{daemon.http_port}/")

        def figures(card: dict[str, Any] | None) -> bool:
            return bool(card and is_number(card["zoneCount"]) and card["lineIn"])

        wait_until(lambda: figures(read_card(page, "cam0")), 60, 0.3)
        shown = read_card(page, "cam0")
        # the lobby card has fetched its (empty) zones and lines at least once
        loaded = "document.querySelector('[data-camera=lobby]')?.dataset.figures === 'loaded'"
        lobby_loaded = bool(wait_until(lambda: page.evaluate(loaded), 60, 0.3))
        lobby = read_card(page, "lobby")
        page.screenshot(path=str(artifacts / "dashboard-zones-phone.png"), full_page=True)
    finally:
        context.close()
    assert shown is not None, "no card for cam0"
    assert not shown["zonesHidden"] and not shown["linesHidden"], shown
    assert shown["zoneRows"] == 1 and shown["lineRows"] == 1, shown
    assert shown["zoneName"] == "hall-floor" and is_number(shown["zoneCount"]), shown
    assert shown["zoneMean"] and shown["zoneMax"] and shown["zoneMean"] != "–", shown
    assert shown["lineName"] == "front-door", shown
    assert is_number(shown["lineIn"]) and is_number(shown["lineOut"]), shown
    assert lobby is not None, "no card for lobby"
    assert lobby_loaded, "the lobby card never loaded its zones and lines"
    assert lobby["zonesHidden"] and lobby["linesHidden"], lobby
    assert lobby["zoneRows"] == 0 and lobby["lineRows"] == 0, lobby
    assert not errors, errors


def test_dashboard_takes_zone_and_line_figures_from_the_events_websocket(browser: Any, daemons: Any) -> None:
    """With the zones and lines routes refused in the browser, the figures still come (the events)."""
    daemon = daemons.start(cameras=("cam0",), analytics=ANALYTICS)
    context = browser.new_context(**PHONE)
    refused: list[str] = []

    def refuse(route: Any) -> None:
        refused.append(route.request.url)
        route.abort()

    try:
        context.route("**/api/v1/cameras/*/zones*", refuse)
        context.route("**/api/v1/cameras/*/lines*", refuse)
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{daemon.http_port}/")

        def figures(card: dict[str, Any] | None) -> bool:
            return bool(card and is_number(card["zoneCount"]) and is_number(card["lineIn"]))

        wait_until(lambda: figures(read_card(page, "cam0")), 60, 0.3)
        shown = read_card(page, "cam0")
        figures_loaded = page.evaluate("document.querySelector('[data-camera=cam0]').dataset.figures")
    finally:
        context.close()
    assert refused, "the dashboard never asked the zones and lines routes"
    assert figures_loaded is None  # no HTTP answer reached the page
    assert shown is not None and not shown["zonesHidden"] and not shown["linesHidden"], shown
    assert shown["zoneName"] == "hall-floor" and is_number(shown["zoneCount"]), shown
    assert shown["lineName"] == "front-door" and is_number(shown["lineIn"]) and is_number(shown["lineOut"]), (
        shown
    )
