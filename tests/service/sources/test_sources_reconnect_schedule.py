"""The default reconnect schedule: a live camera back after an outage is redialled within 5 s.

A real reader on a real loopback address that refuses connections (a bound socket that never
listens), with the camera's defaults; the assertions are on the delays the reader chose, not on time.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator

import pytest
from polling import wait_until

from service.config.model import CameraConfig
from service.hub import CameraHub
from service.sources import LatestFrame, SourceReader

DOCUMENTED_MAX_GAP_S = 5.0
"""docs/DAEMON.md: with the defaults, tries during an outage are at most 5 s apart."""

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def refusing_url() -> Iterator[str]:
    """An RTSP URL on loopback whose port is bound but not listening: every connection is refused."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        yield f"rtsp://127.0.0.1:{sock.getsockname()[1]}/cam"


def test_the_default_delays_stop_growing_at_5_s(
    refusing_url: str, make_cam: Callable[[str], tuple[CameraHub, object]]
) -> None:
    cam, _ = make_cam("cam0")
    camera = CameraConfig(id="cam0", source=refusing_url)
    reader = SourceReader(camera, cam, LatestFrame(), work_side=320)
    reader.start()
    try:
        wait_until(lambda: len(reader.delays) >= 4, 90)
    finally:
        reader.stop()
        assert reader.join(10)
    delays = reader.delays
    assert len(delays) >= 4, delays
    assert delays[0] <= 1.25 and delays[1] <= 2.5, delays  # 1 s, then 2 s, +-25 %
    assert max(delays) <= DOCUMENTED_MAX_GAP_S, delays  # the 4th was 6-10 s with a 30 s cap


def test_the_default_schedule_never_waits_longer_than_documented(
    make_cam: Callable[[str], tuple[CameraHub, object]],
) -> None:
    cam, _ = make_cam("cam0")
    reader = SourceReader(
        CameraConfig(id="cam0", source="rtsp://camera/stream"), cam, LatestFrame(), work_side=320
    )
    schedule = [reader.backoff.next() for _ in range(200)]  # a long outage
    assert max(schedule) <= DOCUMENTED_MAX_GAP_S, schedule
    assert min(schedule[4:]) >= 0.75 * DOCUMENTED_MAX_GAP_S, schedule[:8]  # at the cap, not below it
