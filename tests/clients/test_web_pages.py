"""The dashboard and the viewer in real headless Chromium against a real daemon.

Phone (390x844, touch) and tablet (820x1180) viewports; screenshots go to ``test-artifacts/``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from children import free_port
from clients_support import PHONE, TABLET, WALL, wait_until

VIEWPORTS: dict[str, dict[str, Any]] = {"phone": PHONE, "tablet": TABLET}

PLAYER = "document.querySelector('occupancy-video')"


@pytest.fixture
def new_page(browser: Any) -> Iterator[Any]:
    contexts: list[Any] = []

    def make(viewport: dict[str, Any] = PHONE, init_script: str | None = None, url: str | None = None) -> Any:
        """A page in a new context with ``viewport`` (at ``url`` when given); its errors in ``page.errors``."""
        context = browser.new_context(**viewport)
        if init_script:
            context.add_init_script(init_script)
        contexts.append(context)
        page = context.new_page()
        page.errors = []
        page.on("pageerror", lambda err: page.errors.append(str(err)))
        if url is not None:
            page.goto(url)
        return page

    yield make
    for context in contexts:
        context.close()


def poll(page: Any, expression: str, predicate: Any, timeout: float) -> list[Any]:
    """Evaluate ``expression`` every 0.2 s until ``predicate(values)`` or ``timeout``; all values."""
    values: list[Any] = []

    def holds() -> bool:
        values.append(page.evaluate(expression))
        return bool(predicate(values))

    wait_until(holds, timeout, 0.2)
    return values


def no_sideways_scroll(page: Any) -> bool:
    return bool(page.evaluate("document.documentElement.scrollWidth <= window.innerWidth"))


def is_number(text: str | None) -> bool:
    return text is not None and text.strip().isdigit()


def test_mse_plays_h264_in_this_chromium(new_page: Any) -> None:
    page = new_page()
    page.set_content("<p>mse</p>")
    assert page.evaluate("""MediaSource.isTypeSupported('video/mp4; codecs="avc1.42E01E"')""")


@pytest.mark.parametrize("name", VIEWPORTS)
def test_dashboard_shows_live_counts_that_change(
    name: str, new_page: Any, module_daemon: Any, artifacts: Path
) -> None:
    page = new_page(VIEWPORTS[name], url=f"http://127.0.0.1:{module_daemon.http_port}/")
    count = page.locator('[data-count-for="cam0"]')
    count.wait_for()
    values = poll(
        page,
        "document.querySelector('[data-count-for=cam0]').textContent",
        lambda v: len({x for x in v if is_number(x)}) >= 2,
        15,
    )
    numbers = [int(v) for v in values if is_number(v)]
    assert numbers, f"the count never became a number: {values[-5:]}"
    assert len(set(numbers)) >= 2, f"the count never changed: {sorted(set(numbers))}"
    assert page.locator('[data-state-for="cam0"]').text_content() == "streaming"
    assert is_number(page.locator("[data-total]").text_content())
    poll(page, "document.querySelector('.thumb img').naturalWidth", lambda v: v[-1] > 0, 10)
    assert page.evaluate("document.querySelector('.thumb img').naturalWidth") > 0
    assert page.evaluate("document.querySelector('canvas.chart').width") > 0
    assert no_sideways_scroll(page)
    page.screenshot(path=str(artifacts / f"dashboard-{name}.png"), full_page=True)
    assert page.errors == []


def test_wall_display_total_is_the_sum_of_the_cards(
    new_page: Any, module_daemon: Any, artifacts: Path
) -> None:
    page = new_page(WALL)
    page.goto(f"http://127.0.0.1:{module_daemon.http_port}/")
    expression = """(() => {
        const cards = [...document.querySelectorAll('[data-count-for]')].map(e => e.textContent);
        return [document.querySelector('[data-total]').textContent, cards];
    })()"""
    values = poll(page, expression, lambda v: len(v[-1][1]) == 2 and all(is_number(c) for c in v[-1][1]), 15)
    total, cards = values[-1]
    assert len(cards) == 2 and all(is_number(c) for c in cards), cards
    assert int(total) == sum(int(c) for c in cards)
    boxes = page.evaluate("[...document.querySelectorAll('.card')].map(c => c.getBoundingClientRect().top)")
    assert len(set(boxes)) == 1  # side by side on a wide screen
    assert no_sideways_scroll(page)
    thumbs = "[...document.querySelectorAll('.thumb img')].every(i => i.naturalWidth > 0)"
    poll(page, thumbs, lambda v: v[-1], 15)  # the screenshot with its pictures
    page.screenshot(path=str(artifacts / "dashboard-wall.png"))


@pytest.mark.parametrize("name", VIEWPORTS)
def test_viewer_plays_the_stream_near_the_live_edge(
    name: str, new_page: Any, module_daemon: Any, artifacts: Path
) -> None:
    page = new_page(VIEWPORTS[name], url=f"http://127.0.0.1:{module_daemon.http_port}/view/cam0")
    state = poll(page, f"{PLAYER}.state", lambda v: v[-1] == "playing", 15)
    assert state[-1] == "playing", state[-3:]
    width = poll(page, f"{PLAYER}.video.videoWidth", lambda v: v[-1] > 0, 5)
    assert width[-1] == 320
    t0 = page.evaluate(f"{PLAYER}.video.currentTime")
    times = poll(page, f"{PLAYER}.video.currentTime", lambda v: v[-1] - t0 > 1.0, 30)
    assert times[-1] - t0 > 1.0, f"currentTime stayed near {t0}: {times[-3:]}"
    lag_expr = f"(() => {{ const v = {PLAYER}.video; return v.buffered.end(v.buffered.length - 1) - v.currentTime; }})()"
    lags = poll(page, lag_expr, lambda v: v[-1] < 2.5, 30)  # the player keeps to the live edge
    assert lags[-1] < 2.5, f"{lags[-1]:.2f} s behind the newest frame"
    assert is_number(page.locator('[data-count-for="cam0"]').text_content())
    fit = page.evaluate(f"getComputedStyle({PLAYER}.video).objectFit")
    assert fit == "contain"
    assert no_sideways_scroll(page)
    page.mouse.move(10, 10)  # show the controls for the screenshot (they fade in)
    shown = "getComputedStyle(document.querySelector('.stage .overlay-top')).opacity"
    assert poll(page, shown, lambda v: v[-1] == "1", 10)[-1] == "1"
    page.screenshot(path=str(artifacts / f"viewer-{name}.png"))
    size = VIEWPORTS[name]["viewport"]
    page.set_viewport_size({"width": size["height"], "height": size["width"]})  # rotated
    rect_expr = f"(() => {{ const r = {PLAYER}.getBoundingClientRect(); return [r.width, r.height]; }})()"
    rect = poll(page, rect_expr, lambda v: v[-1] == [size["height"], size["width"]], 10)[-1]
    assert rect == [size["height"], size["width"]]  # the player fills the rotated screen
    assert no_sideways_scroll(page)
    assert page.evaluate("document.documentElement.scrollHeight <= window.innerHeight")
    page.screenshot(path=str(artifacts / f"viewer-{name}-landscape.png"))
    assert page.errors == []


def test_viewer_pauses_while_hidden_and_resumes(new_page: Any, module_daemon: Any) -> None:
    page = new_page(PHONE)
    page.goto(f"http://127.0.0.1:{module_daemon.http_port}/view/cam0")
    assert poll(page, f"{PLAYER}.state", lambda v: v[-1] == "playing", 15)[-1] == "playing"

    def set_hidden(hidden: bool) -> None:
        page.evaluate(
            """hidden => {
                Object.defineProperty(document, 'hidden', {value: hidden, configurable: true});
                Object.defineProperty(document, 'visibilityState', {value: hidden ? 'hidden' : 'visible', configurable: true});
                document.dispatchEvent(new Event('visibilitychange'));
            }""",
            hidden,
        )

    connects = page.evaluate(f"{PLAYER}.stats.connects")
    set_hidden(True)
    assert poll(page, f"{PLAYER}.state", lambda v: v[-1] == "paused", 5)[-1] == "paused"
    set_hidden(False)
    assert poll(page, f"{PLAYER}.state", lambda v: v[-1] == "playing", 15)[-1] == "playing"
    assert page.evaluate(f"{PLAYER}.stats.connects") == connects + 1


def test_viewer_falls_back_to_mjpeg_without_mse(new_page: Any, module_daemon: Any) -> None:
    page = new_page(PHONE, init_script="delete window.MediaSource; delete window.ManagedMediaSource;")
    page.goto(f"http://127.0.0.1:{module_daemon.http_port}/view/cam0")
    assert poll(page, f"{PLAYER}.state", lambda v: v[-1] == "mjpeg", 10)[-1] == "mjpeg"
    width = poll(page, f"{PLAYER}.image.naturalWidth", lambda v: v[-1] > 0, 10)
    assert width[-1] == 320
    assert page.evaluate(f"{PLAYER}.image.src").split("?")[0].endswith("/stream.mjpeg")


def test_viewer_and_dashboard_recover_after_the_daemon_restarts(new_page: Any, daemons: Any) -> None:
    port = free_port()
    first = daemons.start(port=port)
    page = new_page(TABLET)
    page.goto(f"http://127.0.0.1:{port}/view/cam0")
    dashboard = new_page(PHONE)
    dashboard.goto(f"http://127.0.0.1:{port}/")
    assert poll(page, f"{PLAYER}.state", lambda v: v[-1] == "playing", 20)[-1] == "playing"
    state = "document.querySelector('[data-state-for=cam0]')?.textContent"
    assert poll(dashboard, state, lambda v: v[-1] == "streaming", 10)[-1] == "streaming"
    page.evaluate("window.sameDocument = true")
    dashboard.evaluate("window.sameDocument = true")

    daemons.stop(first)
    states = poll(page, f"{PLAYER}.state", lambda v: v[-1] == "reconnecting", 10)
    assert states[-1] == "reconnecting", states[-3:]
    assert poll(dashboard, state, lambda v: v[-1] == "offline", 10)[-1] == "offline"

    daemons.start(port=port)
    states = poll(page, f"{PLAYER}.state", lambda v: v[-1] == "playing", 30)
    assert states[-1] == "playing", states[-3:]
    t0 = page.evaluate(f"{PLAYER}.video.currentTime")
    played = poll(page, f"{PLAYER}.video.currentTime", lambda v: v[-1] > t0 + 0.5, 20)
    assert played[-1] > t0 + 0.5, (t0, played[-3:])
    assert page.evaluate(f"{PLAYER}.stats.connects") >= 2
    counts = poll(
        page, "document.querySelector('[data-count-for=cam0]').textContent", lambda v: is_number(v[-1]), 10
    )
    assert is_number(counts[-1])
    assert poll(dashboard, state, lambda v: v[-1] == "streaming", 15)[-1] == "streaming"
    assert page.evaluate("window.sameDocument") is True  # recovered without a reload
    assert dashboard.evaluate("window.sameDocument") is True


def test_token_is_asked_once_kept_and_used(new_page: Any, daemons: Any, artifacts: Path) -> None:
    daemon = daemons.start(token="open-sesame")
    base = f"http://127.0.0.1:{daemon.http_port}"
    page = new_page(PHONE)
    page.goto(f"{base}/")
    token_input = page.locator("input[name=token]")
    token_input.wait_for(timeout=10_000)
    assert page.locator("input[name=token]").count() == 1  # one form for every failing request
    page.screenshot(path=str(artifacts / "dashboard-token-phone.png"))
    token_input.fill("wrong")
    token_input.press("Enter")
    page.locator("label", has_text="refused").wait_for(timeout=10_000)  # asked again, saying why
    token_input = page.locator("input[name=token]")
    token_input.fill("open-sesame")
    token_input.press("Enter")
    values = poll(
        page,
        "document.querySelector('[data-count-for=cam0]')?.textContent ?? null",
        lambda v: is_number(v[-1]),
        15,
    )
    assert is_number(values[-1]), values[-3:]
    assert page.evaluate("localStorage.getItem('occupancy.token')") == "open-sesame"
    poll(page, "document.querySelector('.thumb img').naturalWidth", lambda v: v[-1] > 0, 10)
    assert page.evaluate("document.querySelector('.thumb img').naturalWidth") > 0  # ?token= on images

    page.goto(f"{base}/view/cam0")  # kept: no second prompt, the video WebSocket carries ?token=
    assert poll(page, f"{PLAYER}.state", lambda v: v[-1] == "playing", 15)[-1] == "playing"
    assert page.locator("input[name=token]").count() == 0
    assert page.errors == []
