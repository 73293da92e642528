"""Zone visits and line crossings in SQLite: from the tracker's passes to rows, ranges and summaries,
reopening, retention, the pending cap, a failed write kept and retried, and the visits still open
when the pipeline stops (real SQLite, the real tracker and pipeline)."""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

import daemon_media as dm
import numpy as np
import pytest
from polling import wait_until

from service.config.model import CameraConfig, ModelConfig, VideoConfig
from service.hub import Hub
from service.pipeline import Pipeline
from service.pipeline.detect import DetectWorker
from service.pipeline.track import CameraTracking
from service.sources.frame import Frame
from service.store import HistoryStore
from service.store import events as store_events
from service.store.history import DB_NAME
from service.types import CameraInfo, CountSnapshot, LineFigure, ZoneFigure

T0 = 1_767_268_800.0  # 2026-01-01T12:00:00Z


def visit_snap(t: float, *visits: tuple[int, float, float], zone: str = "desk") -> CountSnapshot:
    return CountSnapshot("a", 0, 0.0, t, 0, zones=(ZoneFigure(zone, 0, 0.0, 0.0, (), visits),))


def crossing_snap(t: float, *crossings: tuple[int, str], line: str = "door") -> CountSnapshot:
    n_in = sum(d == "in" for _, d in crossings)
    return CountSnapshot("a", 0, 0.0, t, 0, lines=(LineFigure(line, n_in, len(crossings) - n_in, crossings),))


def test_the_trackers_visits_and_crossings_reach_the_store(tmp_path: Path) -> None:
    """One person walks down through a door line and through a zone: the real tracker's pass
    results, turned into snapshots as the detection worker does, become one crossing and one visit."""
    camera = CameraConfig.model_validate({
        "id": "a", "source": "x",
        "lines": [{"id": "door", "points": [[100, 200], [300, 200]], "in_side": "right"}],
        "zones": [{"id": "desk", "type": "polygon", "points": [[150, 225], [250, 225], [250, 305], [150, 305]]}],
    })  # fmt: skip
    tracking = CameraTracking.from_config(camera, 640, 480, 0.5)
    store = HistoryStore(tmp_path, flush_interval_s=60)
    for k, y in enumerate(range(150, 400, 10)):  # 25 passes, 0.5 s apart: y 150 .. 390
        box = np.array([[200, y, 30, 60, 0]], dtype=np.float32)
        step = tracking.step(box, np.array([0.9]), timestamp=T0 + 0.5 * k)
        snap = CountSnapshot(
            "a", 1, 1.0, T0 + 0.5 * k, k, zones=DetectWorker._zones(step), lines=DetectWorker._lines(step)
        )
        store.record(snap)
    assert tracking.zones[0].visits == []  # handed on, not kept by the counter
    assert store.pending_events == 2
    assert store.flush()
    visits = store.zone_visits("a", "desk", T0, T0 + 60)
    crossings = store.line_crossings("a", "door", T0, T0 + 60)
    store.close()
    # inside for y 230 .. 300 (passes 8 .. 15), seen outside at pass 16: the visit ends at pass 15
    assert [(v.entered_at - T0, v.left_at - T0) for v in visits.rows] == [(4.0, 7.5)]
    assert visits.visits == 1 and visits.mean_dwell_s == visits.max_dwell_s == pytest.approx(3.5)
    assert [(c.direction, c.track_id) for c in crossings.rows] == [("in", visits.rows[0].track_id)]
    assert crossings.rows[0].timestamp == T0 + 3.0  # settled beyond the dead band at y 210 (pass 6)
    assert (crossings.total_in, crossings.total_out) == (1, 0)


def test_ranges_limits_and_summaries_survive_reopening(tmp_path: Path) -> None:
    store = HistoryStore(tmp_path, flush_interval_s=60)
    store.record(visit_snap(T0 + 10, (1, T0, T0 + 10), (2, T0 + 4, T0 + 10)))  # 10 s and 6 s
    store.record(visit_snap(T0 + 30, (3, T0 + 28, T0 + 30)))  # 2 s
    store.record(visit_snap(T0 + 30, (9, T0 + 1, T0 + 30), zone="sofa"))
    store.record(crossing_snap(T0 + 5, (1, "in")))
    store.record(crossing_snap(T0 + 6, (2, "in"), (3, "out")))
    store.record(crossing_snap(T0 + 40, (4, "out")))
    assert store.flush()
    store.close()

    store = HistoryStore(tmp_path)  # a restart: everything is read back from the file
    try:
        every = store.zone_visits("a", "desk", T0, T0 + 60)
        assert [v.track_id for v in every.rows] == [1, 2, 3]  # by the time they ended
        assert every.visits == 3 and every.mean_dwell_s == pytest.approx(6.0) and every.max_dwell_s == 10.0
        first = store.zone_visits("a", "desk", T0, T0 + 60, limit=1)
        assert len(first.rows) == 1 and first.visits == 3  # the summary covers the whole range
        later = store.zone_visits("a", "desk", T0 + 10.5, T0 + 30)  # since <= left_at < until
        assert later.rows == () and later.visits == 0 and later.mean_dwell_s == 0.0
        assert [v.track_id for v in store.zone_visits("a", "sofa", T0, T0 + 60).rows] == [9]
        assert store.zone_visits("b", "desk", T0, T0 + 60).visits == 0

        window = store.line_crossings("a", "door", T0, T0 + 10)
        assert [(c.track_id, c.direction, c.timestamp - T0) for c in window.rows] == [
            (1, "in", 5.0), (2, "in", 6.0), (3, "out", 6.0),
        ]  # fmt: skip
        assert (window.total_in, window.total_out) == (2, 1)
        assert (store.line_crossings("a", "door", T0 + 6, T0 + 60).total_out) == 2
        assert store.line_crossings("a", "door", T0, T0 + 60, limit=2).total_in == 2
    finally:
        store.close()


def test_retention_deletes_old_visits_and_crossings(tmp_path: Path) -> None:
    now = T0
    store = HistoryStore(tmp_path, retention_days=1, clock=lambda: now)
    old, recent = now - 2 * 86_400, now - 100
    store.record(visit_snap(old, (1, old - 5, old)))
    store.record(visit_snap(recent, (2, recent - 5, recent)))
    store.record(crossing_snap(old, (1, "in")))
    store.record(crossing_snap(recent, (2, "out")))
    assert store.flush()
    assert store.enforce_retention() == 3  # the old second's count row, visit and crossing
    assert [v.track_id for v in store.zone_visits("a", "desk", 0, now).rows] == [2]
    assert [c.track_id for c in store.line_crossings("a", "door", 0, now).rows] == [2]
    store.close()


def test_pending_events_are_capped_oldest_dropped_first(tmp_path: Path) -> None:
    store = HistoryStore(tmp_path, flush_interval_s=60, max_pending=3)
    for k in range(5):  # five passes in one second: one count row, five crossings
        store.record(crossing_snap(T0 + 0.1 * k, (k, "in")))
    assert store.pending_events == 3 and store.dropped == 2
    assert store.flush()
    assert [c.track_id for c in store.line_crossings("a", "door", T0, T0 + 60).rows] == [2, 3, 4]
    store.close()


def test_a_failed_write_keeps_the_events_and_the_retry_writes_them(tmp_path: Path) -> None:
    states: list[str | None] = []
    store = HistoryStore(tmp_path, flush_interval_s=60, on_degraded=states.append)
    other = sqlite3.connect(tmp_path / DB_NAME, isolation_level=None)
    other.execute("DROP TABLE zone_visits")  # the write of the next batch fails
    store.record(visit_snap(T0 + 10, (1, T0, T0 + 10)))
    store.record(crossing_snap(T0 + 11, (1, "out")))
    assert not store.flush()
    assert store.pending_events == 2 and states and states[-1] is not None
    assert store.line_crossings("a", "door", T0, T0 + 60).rows == ()  # rolled back with the batch
    other.executescript(store_events.SCHEMA)  # the table is back
    other.close()
    store.record(crossing_snap(T0 + 12, (2, "in")))  # newer than the ones kept
    assert store.flush() and states[-1] is None
    assert [v.track_id for v in store.zone_visits("a", "desk", T0, T0 + 60).rows] == [1]
    assert [c.track_id for c in store.line_crossings("a", "door", T0, T0 + 60).rows] == [1, 2]
    store.close()


def test_a_crossing_reported_passes_later_keeps_the_time_it_happened(tmp_path: Path) -> None:
    store = HistoryStore(tmp_path, flush_interval_s=60)
    line = LineFigure("door", 1, 0, ((5, "in"),), (T0 + 1.5,))  # crossed at 1.5 s, reported at 3 s
    store.record(CountSnapshot("a", 0, 0.0, T0 + 3, 0, lines=(line,)))
    assert store.flush()
    assert [c.timestamp for c in store.line_crossings("a", "door", T0, T0 + 60).rows] == [T0 + 1.5]
    store.close()


def test_visits_open_when_the_pipeline_stops_are_stored(tmp_path: Path, constant_detector) -> None:  # type: ignore[no-untyped-def]
    """The real pipeline (its detection thread, the tracker) with a detector that finds the same 16
    people in every frame: 4 of them sit in the zone; stopping ends their visits at their last pass."""
    camera = CameraConfig.model_validate({
        "id": "a", "source": "x",
        "zones": [{"id": "corner", "type": "polygon", "points": [[0, 0], [160, 0], [160, 160], [0, 160]]}],
    })  # fmt: skip
    store = HistoryStore(tmp_path, flush_interval_s=60)
    hub = Hub([CameraInfo("a", "a", "x", zones=("corner",))])
    seen: list[CountSnapshot] = []
    hub.get("a").counts.subscribe(seen.append)  # type: ignore[union-attr]
    pipeline = Pipeline([camera], hub, constant_detector, ModelConfig(), VideoConfig(), sinks=[store.record])
    pipeline.start()
    try:
        for k in range(3):
            image = dm.moving_frame(k, 320, 320)
            pipeline.mailbox("a").put(Frame(image, k, time.monotonic(), T0 + k, original_size=(320, 320)))
            assert wait_until(lambda k=k: len(seen) > k, timeout=20.0)
    finally:
        pipeline.stop()
    assert [z.count for z in seen[-1].zones] == [4] and all(not z.visits for s in seen for z in s.zones)
    assert store.flush()
    visits = store.zone_visits("a", "corner", T0 - 60, T0 + 60)
    store.close()
    assert [(v.entered_at - T0, v.left_at - T0) for v in visits.rows] == [(0.0, 2.0)] * 4
    assert sorted(v.track_id for v in visits.rows) == sorted(seen[-1].zones[0].track_ids)
