"""The detection worker serves every camera: with more cameras than fit in one batch, the ones
that waited longest go first, so no camera is starved by the others (issue 29, item 4).

A real ``DetectWorker`` and a real SARM network (``constant_detector``); three cameras fed new
frames all the time, one camera a pass (``max_batch=1``)."""

from __future__ import annotations

import threading
import time

import daemon_media as dm
from polling import wait_until

from service.config.model import CameraConfig
from service.hub import Hub
from service.pipeline.count import MedianSmoother
from service.pipeline.detect import CameraSlot, DetectWorker
from service.sources.frame import Frame, LatestFrame
from service.types import CameraInfo, CountSnapshot

CAMERAS = ("a", "b", "c")


def test_one_camera_a_pass_still_serves_every_camera_in_turn(constant_detector) -> None:  # type: ignore[no-untyped-def]
    hub = Hub([CameraInfo(c, c, "test") for c in CAMERAS])
    wake = threading.Event()
    slots = []
    for camera in CAMERAS:
        cam = hub.get(camera)
        assert cam is not None
        config = CameraConfig.model_validate({"id": camera, "source": "x", "tracking": {"enabled": False}})
        slots.append(CameraSlot(config, cam, LatestFrame(on_put=wake.set), MedianSmoother(1)))
    passes: list[str] = []
    lock = threading.Lock()

    def seen(camera: str):  # type: ignore[no-untyped-def]
        def add(_snapshot: CountSnapshot) -> None:
            with lock:
                passes.append(camera)

        return add

    for slot in slots:
        slot.cam.counts.subscribe(seen(slot.config.id))
    worker = DetectWorker(constant_detector, slots, max_batch=1, wake=wake)
    stop = threading.Event()

    def feed() -> None:
        index = 0
        while not stop.is_set():
            for slot in slots:  # every camera always has a new frame waiting
                slot.mailbox.put(
                    Frame(dm.moving_frame(index, 320, 320), index, time.monotonic(), time.time())
                )
            index += 1
            stop.wait(0.01)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    worker.start()
    try:
        assert wait_until(lambda: len(passes) >= 30, 120), passes
    finally:
        stop.set()
        worker.stop()
        worker.join(10)
        feeder.join(5)
    with lock:
        done = list(passes)
    assert worker.batch_sizes and set(worker.batch_sizes) == {1}
    per_camera = {c: done.count(c) for c in CAMERAS}
    assert max(per_camera.values()) - min(per_camera.values()) <= 2, per_camera  # in turn, none starved
    # the longest waiting goes first: no camera is served twice before each other one once
    for i in range(len(done) - len(CAMERAS) + 1):
        assert len(set(done[i : i + len(CAMERAS)])) == len(CAMERAS), done
