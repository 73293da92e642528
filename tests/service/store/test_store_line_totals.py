"""Counting lines' in/out totals in SQLite: written with the counts, read back after a restart, and
the pipeline's lines starting from them (real SQLite, the real pipeline with a weights-file detector)."""

from __future__ import annotations

import time
from pathlib import Path

import daemon_media as dm
from polling import wait_until

from service.config.model import CameraConfig, ModelConfig, VideoConfig
from service.hub import Hub
from service.pipeline import Pipeline
from service.sources.frame import Frame
from service.store.history import HistoryStore
from service.types import CameraInfo, CountSnapshot, LineFigure


def _snap(t: float, n_in: int, n_out: int) -> CountSnapshot:
    return CountSnapshot("a", 1, 1.0, t, 0, (), lines=(LineFigure("door", n_in, n_out),))


def test_line_totals_survive_reopening_the_store(tmp_path: Path) -> None:
    store = HistoryStore(tmp_path, flush_interval_s=60)
    store.record(_snap(1000.0, 1, 0))
    store.record(_snap(1001.0, 3, 2))  # the latest totals win
    assert store.flush()
    store.close()
    again = HistoryStore(tmp_path)
    try:
        assert again.line_totals() == {"a": {"door": (3, 2)}}
    finally:
        again.close()


def test_the_pipeline_starts_its_lines_from_the_stored_totals(tmp_path: Path, constant_detector) -> None:  # type: ignore[no-untyped-def]
    camera = CameraConfig.model_validate(
        {"id": "a", "source": "x", "lines": [{"id": "door", "points": [[0, 10], [300, 10]]}]}
    )
    store = HistoryStore(tmp_path, flush_interval_s=60)
    store.record(_snap(1000.0, 12, 9))  # what a previous run of the daemon left
    assert store.flush()
    store.close()

    store = HistoryStore(tmp_path, flush_interval_s=60)  # the restart
    hub = Hub([CameraInfo("a", "a", "x")])
    seen: list[CountSnapshot] = []
    hub.get("a").counts.subscribe(seen.append)  # type: ignore[union-attr]
    pipeline = Pipeline([camera], hub, constant_detector, ModelConfig(), VideoConfig(),
                        sinks=[store.record], line_totals=store.line_totals())  # fmt: skip
    pipeline.start()
    try:
        image = dm.moving_frame(0, 320, 320)
        pipeline.mailbox("a").put(Frame(image, 0, time.monotonic(), time.time(), original_size=(320, 320)))
        assert wait_until(lambda: seen, timeout=20.0)
    finally:
        pipeline.stop()
    assert [(line.line, line.total_in, line.total_out) for line in seen[0].lines] == [("door", 12, 9)]
    assert store.flush()
    store.close()
    assert HistoryStore(tmp_path).line_totals() == {"a": {"door": (12, 9)}}
