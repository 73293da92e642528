"""The pages' other ways to watch, in real headless Chromium against a real daemon: the viewer's native
HLS fallback, the dashboard card's RTSP and HLS links."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import m3u8
import pytest
from clients_support import PHONE, wait_until

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))
from rtsp_camera import RtspCamera

PLAYER = "document.querySelector('occupancy-video')"
# Chromium has no native HLS: pretend to be a player that has it (and no MSE), as Safari on an
# iPhone before iOS 17.1 or a smart TV is.
NATIVE_HLS_ONLY = """
delete window.MediaSource; delete window.ManagedMediaSource;
const canPlay = HTMLMediaElement.prototype.canPlayType;
HTMLMediaElement.prototype.canPlayType = function (type) {
  return type === 'application/vnd.apple.mpegurl' ? 'maybe' : canPlay.call(this, type);
};
window.playerStates = [];
document.addEventListener('statechange', (e) => window.playerStates.push(
  {state: e.detail.state, detail: e.detail.detail, src: e.target.video.src}), true);
"""


@pytest.fixture(scope="module")
def rtsp_daemon(
    scene_weights: Path, scene_clip: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Any]:
    """A daemon with RTSP on (any free port) and the scene clip as ``cam0``."""
    from service.app import Daemon
    from service.config.model import CameraConfig, DaemonConfig

    config = DaemonConfig(
        cameras=[CameraConfig(id="cam0", source=str(scene_clip), loop=True)],
        data_dir=tmp_path_factory.mktemp("data"),
    )
    config.model.weights = scene_weights
    config.model.detector = "sarm"  # the auto lifecycle has tests of its own
    config.video.gop = 15
    config.zenoh.enabled = False
    config.http.port = 0
    config.rtsp.enabled = RtspCamera.available()
    config.rtsp.port = 0
    with Daemon(config) as daemon:
        cam = daemon.hub.get("cam0")
        wait_until(lambda: cam.video_format is not None, 30)
        yield daemon


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    contexts: list[Any] = []

    def make(init_script: str | None = None) -> Any:
        context = browser.new_context(**PHONE)
        if init_script:
            context.add_init_script(init_script)
        contexts.append(context)
        return context.new_page()

    yield make
    for context in contexts:
        context.close()


def poll(page: Any, expression: str, predicate: Any, timeout: float) -> Any:
    value = None

    def check() -> bool:
        nonlocal value
        value = page.evaluate(expression)
        return bool(predicate(value))

    wait_until(check, timeout, 0.2)
    return value


def test_viewer_without_mse_plays_native_hls_before_mjpeg(page: Any, rtsp_daemon: Any) -> None:
    viewer = page(NATIVE_HLS_ONLY)
    viewer.goto(f"http://127.0.0.1:{rtsp_daemon.http_port}/view/cam0")

    # Chromium cannot really play the playlist: the player takes HLS, the <video> fails, and it
    # goes on to MJPEG (what a TV whose HLS breaks gets too)
    def settled(states: list[dict[str, str]]) -> list[dict[str, str]]:
        # (setting each attribute restarts the player: what counts is where the last start went)
        return [s for s in states if s["state"] != "idle"][-2:]

    def fell_back(states: list[dict[str, str]]) -> bool:
        last = settled(states)
        return [s["state"] for s in last] == ["hls", "mjpeg"] and last[1]["detail"] == "HLS playback failed"

    states = poll(viewer, "window.playerStates", fell_back, 45)
    assert fell_back(states), states
    last = settled(states)
    hls = last[0]
    assert hls["src"].split("?")[0].endswith("/api/v1/cameras/cam0/hls/index.m3u8")
    # the URL the player was given is a playlist that parses and lists segments
    playlist = m3u8.loads(httpx.get(hls["src"], timeout=30).text)
    assert [s for s in playlist.segments if s.uri] and playlist.is_independent_segments

    plain = page("delete window.MediaSource; delete window.ManagedMediaSource;")  # no HLS either
    plain.goto(f"http://127.0.0.1:{rtsp_daemon.http_port}/view/cam0")
    assert poll(plain, f"{PLAYER}.state", lambda v: v == "mjpeg", 30) == "mjpeg"


def test_dashboard_card_shows_the_rtsp_and_hls_urls(page: Any, rtsp_daemon: Any) -> None:
    if rtsp_daemon.rtsp is None:
        pytest.skip("GStreamer RTSP server (gi) is not installed")
    dashboard = page()
    dashboard.goto(f"http://127.0.0.1:{rtsp_daemon.http_port}/")
    links = "[...document.querySelectorAll('[data-camera=cam0] .stream-links a')].map(a => a.dataset.url)"
    urls = poll(dashboard, links, lambda v: len(v) == 2, 10)
    assert urls[0] == f"rtsp://127.0.0.1:{rtsp_daemon.rtsp.port}/cam0"
    assert urls[1].endswith("/api/v1/cameras/cam0/hls/index.m3u8")
    assert "open in VLC" in dashboard.inner_text("[data-camera=cam0] .stream-links")
