"""Track ids on the boxes of ``{prefix}/{camera}/detections`` (real Zenoh sessions on loopback)."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from polling import wait_until
from zenoh_support import Collector, free_port, subscribed, subscriber_matched

from service.config.model import ZenohConfig
from service.hub import Hub
from service.publishers.zenoh import ZenohPublisher
from service.types import CameraInfo, CountSnapshot, Detection

pytestmark = pytest.mark.timeout(60)


def _published(snap: CountSnapshot, arrived: Callable[[Collector], object]) -> Collector:
    """Publish ``snap`` for ``cam0`` through a peer :class:`ZenohPublisher`; the subscriber's record
    of ``site/**`` once ``arrived(got)`` holds."""
    port = free_port()
    hub = Hub([CameraInfo(id="cam0", name="cam0", source="file:cam0.mp4")])
    cfg = ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], key_prefix="site")
    with (
        ZenohPublisher(hub, cfg) as pub,
        subscribed("site/**", mode="peer", connect=[f"tcp/127.0.0.1:{port}"]) as got,
    ):
        assert wait_until(lambda: pub.connected, 10)
        assert subscriber_matched(pub, "site/cam0/detections"), "the subscription never reached the publisher"
        cam = hub.get("cam0")
        assert cam is not None
        cam.counts.publish(snap)
        assert got.wait_for(lambda: arrived(got), 10)
    return got


def test_zenoh_detections_carry_track_ids() -> None:
    dets = (
        Detection((10.0, 20.0, 30.0, 60.0, 15.0), 0.9, track_id=3),
        Detection((50.0, 20.0, 30.0, 60.0, 0.0), 0.4),
    )
    got = _published(CountSnapshot("cam0", 2, 2.0, time.time(), 1, dets), lambda got: got.on("/detections"))
    boxes = got.json_on("/detections")[-1]["detections"]
    assert boxes[0]["track_id"] == 3 and "track_id" not in boxes[1]


def test_zenoh_zone_and_line_keys() -> None:
    from service.types import LineFigure, ZoneFigure

    snap = CountSnapshot(
        "cam0", 1, 1.0, 1_767_268_800.5, 4, (),
        zones=(ZoneFigure("desk", 1, 2.0, 2.0, (3,)),),
        lines=(LineFigure("door", 5, 2, ((3, "out"),)),),
    )  # fmt: skip
    got = _published(snap, lambda got: got.on("/zones/desk/count") and got.on("/lines/door"))
    zone = got.json_on("/zones/desk/count")[-1]
    line = got.json_on("/lines/door")[-1]
    assert got.on("/lines/door")[-1]["key"] == "site/cam0/lines/door"
    assert zone["count"] == 1 and zone["track_ids"] == [3] and zone["frame"] == 4
    assert (line["in"], line["out"], line["crossings"]) == (5, 2, [{"track_id": 3, "direction": "out"}])
    assert line["timestamp"] == "2026-01-01T12:00:00.500Z"
