"""State changes as the log and the status topic say them: ``camera demo: stopped (stop requested)``."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from polling import wait_until

from service.config.model import CameraConfig
from service.sources import LatestFrame, SourceReader
from service.sources.reader import STOP_REQUESTED, state_message
from service.types import CameraState


def test_state_message_says_the_state_once_and_the_reason_in_brackets() -> None:
    assert (
        state_message("demo", CameraState.STOPPED, STOP_REQUESTED) == "camera demo: stopped (stop requested)"
    )
    assert state_message("demo", CameraState.STOPPED, "end of file") == "camera demo: stopped (end of file)"
    assert state_message("cam0", CameraState.STARTING) == "camera cam0: starting"


def test_stopping_a_looping_file_logs_stopped_with_its_reason_not_stopped_twice(
    clip: Path,
    make_cam,  # type: ignore[no-untyped-def]
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="service.sources.reader")
    cam, log = make_cam("demo")
    reader = SourceReader(
        CameraConfig(id="demo", source=str(clip), loop=True), cam, LatestFrame(), work_side=320
    )
    reader.start()
    try:
        assert log.wait_for(CameraState.STREAMING, 20) is not None
        assert wait_until(lambda: cam.counters.frames_in >= 3, 20), "fewer than 3 frames"
    finally:
        reader.stop()
        assert reader.join(10)
    stopped = log.wait_for(CameraState.STOPPED, 5)
    assert stopped is not None and stopped.detail == STOP_REQUESTED
    lines = [r.getMessage() for r in caplog.records if r.name == "service.sources.reader"]
    assert "camera demo: stopped (stop requested)" in lines, lines
    assert not any("stopped stopped" in line for line in lines), lines
    assert any(line.startswith("camera demo: streaming (") for line in lines), lines
