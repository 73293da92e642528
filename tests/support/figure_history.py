"""A history store holding known zone visits and line crossings of camera ``lobby`` (zone ``desk``,
line ``door``), for the HTTP and Zenoh tests of their history: the same rows, the same answers.

Visits (track, entered, left): (1, T0, T0+10), (2, T0+4, T0+10), (3, T0+28, T0+30): 10, 6, 2 s.
Crossings (track, direction, time): (1, in, T0+5), (2, in, T0+6.25), (3, out, T0+6.25), (4, out, T0+40).
"""

from __future__ import annotations

from pathlib import Path

from service.store import HistoryStore
from service.types import CountSnapshot, LineFigure, ZoneFigure

T0 = 1_767_268_800.0  # 2026-01-01T12:00:00Z


def snap(t: float, visits: tuple[tuple[int, float, float], ...] = (), crossings: tuple[tuple[int, str], ...] = ()) -> CountSnapshot:  # fmt: skip
    """A pass of ``lobby`` at ``t`` whose zone ``desk`` ended ``visits`` and line ``door`` counted ``crossings``."""
    return CountSnapshot(
        "lobby", 0, 0.0, t, 0,
        zones=(ZoneFigure("desk", 0, 0.0, 0.0, (), visits),),
        lines=(LineFigure("door", 0, 0, crossings),),
    )  # fmt: skip


def figure_store(folder: Path) -> HistoryStore:
    """A started store in ``folder`` with the rows above committed (close it after use)."""
    history = HistoryStore(folder, flush_interval_s=60)
    history.record(snap(T0 + 10, visits=((1, T0, T0 + 10), (2, T0 + 4, T0 + 10))))
    history.record(snap(T0 + 30, visits=((3, T0 + 28, T0 + 30),)))
    history.record(snap(T0 + 5, crossings=((1, "in"),)))
    history.record(snap(T0 + 6.25, crossings=((2, "in"), (3, "out"))))
    history.record(snap(T0 + 40, crossings=((4, "out"),)))
    assert history.flush()
    return history
