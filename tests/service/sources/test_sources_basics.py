"""Redaction, the one-slot mailbox and source kinds."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from service.sources import Frame, LatestFrame, SourceKind, redact_url, source_kind
from service.sources.redact import redact_text, url_secrets


@pytest.mark.parametrize(
    ("url", "shown"),
    [
        ("rtsp://admin:hunter2@10.0.0.5:554/s1", "rtsp://***@10.0.0.5:554/s1"),
        ("rtsps://user@cam.local/live", "rtsps://***@cam.local/live"),
        ("https://cam/video.mjpg?user=a&password=hunter2", "https://cam/video.mjpg?user=a&password=***"),
        ("/var/clips/a.mp4", "/var/clips/a.mp4"),
        ("rtsp://10.0.0.5/s1", "rtsp://10.0.0.5/s1"),
    ],
)
def test_redact_url(url: str, shown: str) -> None:
    assert redact_url(url) == shown
    assert "hunter2" not in redact_url(url)


def test_redact_text_removes_secrets_from_ffmpeg_messages() -> None:
    url = "rtsp://admin:p%40ss@10.0.0.5/s1"
    message = f"cannot open: Connection refused: '{url}' (password p%40ss)"
    cleaned = redact_text(message, url_secrets(url))
    assert "p%40ss" not in cleaned and "p@ss" not in cleaned


def test_short_secrets_are_removed_only_where_they_stand_alone() -> None:
    url = "rtsp://u:pw@10.0.0.5/s1"
    message = "cannot open: Connection refused (user u, password pw, 'pw', u:pw)"
    cleaned = redact_text(message, url_secrets(url))
    assert cleaned == "cannot open: Connection refused (user ***, password ***, '***', ***:***)"


def frame(i: int) -> Frame:
    return Frame(np.zeros((2, 2, 3), np.uint8), i, time.monotonic(), time.time())


def test_mailbox_keeps_only_the_latest_and_counts_drops() -> None:
    box = LatestFrame()
    for i in range(5):
        box.put(frame(i))
    got = box.take(timeout=0.1)
    assert got is not None and got.index == 4
    assert box.dropped == 4
    assert box.take(timeout=0.05) is None  # nothing new
    assert box.peek() is got  # peek still sees it


def test_mailbox_take_wakes_on_put_and_on_close() -> None:
    box = LatestFrame()
    threading.Timer(0.05, lambda: box.put(frame(7))).start()
    got = box.take(timeout=30)
    assert got is not None and got.index == 7
    threading.Timer(0.05, box.close).start()
    taken: list[Frame | None] = []
    waiter = threading.Thread(target=lambda: taken.append(box.take()), daemon=True)  # no timeout
    waiter.start()
    waiter.join(30)  # only close() can end a take() without a timeout
    assert not waiter.is_alive() and taken == [None]


@pytest.mark.parametrize(
    ("source", "kind"),
    [
        ("rtsp://x/y", SourceKind.RTSP),
        ("RTSPS://x/y", SourceKind.RTSP),
        ("http://x/y.mjpg", SourceKind.HTTP),
        ("https://x/live.m3u8", SourceKind.HTTP),
        ("/dev/video0", SourceKind.V4L2),
        ("/data/*.jpg", SourceKind.IMAGES),
        ("clip.mp4", SourceKind.FILE),
    ],
)
def test_source_kind(source: str, kind: SourceKind) -> None:
    assert source_kind(source) is kind
