"""The dashboard's site-adaptation and counting lines, in real headless Chromium against a real
daemon: camera ``cam0`` adapts in the background (``adaptation.enabled``; it needs 2000 frames an
hour apart, so it stays collecting), camera ``lobby`` does not adapt, so its card shows no adaptation
line and asks the route once; under ``model.detector: auto`` the card says the camera is learning and
the teacher counts it."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from clients_support import PHONE, wait_until

SETTINGS = {"cam0": {"adaptation": {"enabled": True, "frames": 2000, "interval_s": 3600}}}

COUNTING = """(() => {
  const el = document.querySelector('[data-counting-for="%s"]');
  if (!el) return null;
  return {hidden: el.hidden, phase: el.dataset.countingPhase || null,
          detector: el.dataset.countingDetector || null, text: el.textContent.trim()};
})()"""

READ = """(() => {
  const el = document.querySelector('[data-adaptation-for="%s"]');
  if (!el) return null;
  return {
    hidden: el.hidden || getComputedStyle(el).display === 'none',
    state: el.dataset.adaptationState || null,
    text: el.textContent.trim(),
    loaded: el.closest('[data-camera]').dataset.figures === 'loaded',
  };
})()"""


def read(page: Any, camera: str) -> dict[str, Any] | None:
    result = page.evaluate(READ % camera)
    return result if isinstance(result, dict) else None


def test_dashboard_shows_where_a_cameras_adaptation_stands(
    browser: Any, daemons: Any, artifacts: Path
) -> None:
    daemon = daemons.start(cameras=("cam0", "lobby"), analytics=SETTINGS)
    context = browser.new_context(**PHONE)
    errors: list[str] = []
    asked: list[str] = []
    try:
        page = context.new_page()
        page.on("pageerror", lambda err: errors.append(str(err)))
        page.on("request", lambda r: asked.append(r.url.split("?")[0]))
        page.goto(f"http://127.0.0.1:{daemon.http_port}/")
        deadline = time.monotonic() + 60

        def collecting(card: dict[str, Any] | None) -> bool:
            return bool(card and card["state"] and "1/2000" in card["text"])

        wait_until(lambda: collecting(read(page, "cam0")), 60, 0.3)
        cam0 = read(page, "cam0")
        wait_until(lambda: bool((read(page, "lobby") or {}).get("loaded")), 60, 0.3)
        lobby = read(page, "lobby")
        zones = "/cameras/lobby/zones"  # the lobby card's second round of figures: 30 s while live
        while time.monotonic() < deadline + 40 and sum(u.endswith(zones) for u in asked) < 2:
            page.wait_for_timeout(300)  # (Playwright delivers request events only inside its calls)
        zone_rounds = sum(u.endswith(zones) for u in asked)
        page.screenshot(path=str(artifacts / "dashboard-adaptation-phone.png"), full_page=True)
    finally:
        context.close()
    assert cam0 is not None and not cam0["hidden"], cam0
    assert cam0["state"] == "collecting" and "1/2000 frames collected" in cam0["text"], cam0
    assert lobby is not None and lobby["loaded"] and lobby["hidden"] and lobby["state"] is None, lobby
    assert zone_rounds >= 2, asked
    lobby_asks = [u for u in asked if u.endswith("/cameras/lobby/adaptation")]
    assert len(lobby_asks) == 1, lobby_asks  # after the first 404 it is not asked again
    assert any(u.endswith("/cameras/cam0/adaptation") for u in asked)
    assert not errors, errors


def test_dashboard_says_what_counts_a_camera_and_why(browser: Any, daemons: Any, artifacts: Path) -> None:
    """auto: the camera is learning (collecting frames for SARM) and the teacher counts it; the
    second daemon's camera counts with SARM only (model.detector: sarm)."""
    learning = daemons.start(cameras=("cam0",), analytics=SETTINGS, detector="auto", detect_hz=None)
    fixed = daemons.start(cameras=("lobby",))
    context = browser.new_context(**PHONE)
    try:
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{learning.http_port}/")
        deadline = time.monotonic() + 90
        cam0 = page.evaluate(COUNTING % "cam0")
        while time.monotonic() < deadline and not (cam0 and "frames" in cam0["text"]):
            page.wait_for_timeout(300)
            cam0 = page.evaluate(COUNTING % "cam0")
        page.screenshot(path=str(artifacts / "dashboard-counting-learning.png"), full_page=True)
        page.goto(f"http://127.0.0.1:{fixed.http_port}/")
        lobby = page.evaluate(COUNTING % "lobby")
        while time.monotonic() < deadline and not (lobby and lobby["text"]):
            page.wait_for_timeout(300)
            lobby = page.evaluate(COUNTING % "lobby")
    finally:
        context.close()
    assert cam0 is not None and not cam0["hidden"], cam0
    assert cam0["phase"] == "learning" and cam0["detector"] == "teacher", cam0
    assert (
        cam0["text"].startswith("Learning this camera: ")
        and "/2000 frames; counting with the teacher" in cam0["text"]
    )
    assert lobby is not None and lobby["detector"] == "sarm" and lobby["phase"] == "proven", lobby
    assert "SARM only (model.detector: sarm)" in lobby["text"], lobby
