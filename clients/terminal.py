"""What ``occupancy watch`` prints: a board of per-camera rows, drawn three ways.

- :class:`TtyView`: one line per camera plus a total, redrawn in place with ANSI cursor movement;
- :class:`LineView`: a plain line per update (pipes, logs);
- :class:`JsonView`: one JSON object per update per line.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Protocol, TextIO

from clients.results import CountEvent, Event, StatusEvent

CLEAR_LINE = "\x1b[2K"


def cursor_up_lines(n: int) -> str:
    """ANSI: move the cursor to the start of the line ``n`` lines up."""
    return f"\x1b[{n}F" if n > 0 else ""


def iso(timestamp: float | None) -> str | None:
    if timestamp is None:
        return None
    return datetime.fromtimestamp(timestamp, tz=UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@dataclass(slots=True)
class Row:
    """One camera's latest state as the board shows it."""

    camera: str
    state: str = "?"
    count: int | None = None
    smoothed: float | None = None
    timestamp: float | None = None
    frame: int | None = None
    updates: int = 0

    def to_json(self) -> dict[str, object]:
        return {
            "camera": self.camera,
            "state": self.state,
            "count": self.count,
            "smoothed": self.smoothed,
            "timestamp": iso(self.timestamp),
            "frame": self.frame,
        }


class Board:
    """Rows in a stable order: the cameras given first, new ones appended as they appear."""

    def __init__(self, cameras: list[str] | None = None) -> None:
        self.rows: dict[str, Row] = {c: Row(c) for c in cameras or ()}

    def apply(self, event: Event) -> Row:
        row = self.rows.get(event.camera)
        if row is None:
            row = self.rows[event.camera] = Row(event.camera)
        if isinstance(event, CountEvent):
            row.count, row.smoothed = event.count, event.smoothed
            row.timestamp, row.frame = event.timestamp, event.frame
            if row.state in ("?", "starting"):
                row.state = "streaming"
        elif isinstance(event, StatusEvent):
            row.state = event.state
        row.updates += 1
        return row

    def set_state(self, camera: str, state: str) -> Row:
        """A state that is the link's, not the camera's (``offline`` while the daemon is away)."""
        row = self.rows.setdefault(camera, Row(camera))
        row.state = state
        row.updates += 1
        return row

    @property
    def total(self) -> int:
        return sum(r.count or 0 for r in self.rows.values())


def format_row(row: Row, width: int) -> str:
    """``cam0           streaming        3 people  (smoothed   3.0)  12:00:01``."""
    count = f"{row.count:>5}" if row.count is not None else "    -"
    smoothed = f"{row.smoothed:6.1f}" if row.smoothed is not None else "     -"
    when = datetime.fromtimestamp(row.timestamp).strftime("%H:%M:%S") if row.timestamp else "--:--:--"
    return f"{row.camera:<{width}}  {row.state:<12} {count} people  (smoothed {smoothed})  {when}"


def format_line(row: Row) -> str:
    """A plain, greppable line for one update."""
    return (
        f"{iso(row.timestamp) or '-'} {row.camera} state={row.state} "
        f"count={'-' if row.count is None else row.count} "
        f"smoothed={'-' if row.smoothed is None else f'{row.smoothed:.1f}'} "
        f"frame={'-' if row.frame is None else row.frame}"
    )


class View(Protocol):
    def update(self, board: Board, row: Row) -> None: ...

    def finish(self, board: Board) -> None: ...


class JsonView:
    def __init__(self, out: TextIO) -> None:
        self.out = out

    def update(self, board: Board, row: Row) -> None:
        self.out.write(json.dumps(row.to_json(), separators=(",", ":")) + "\n")
        self.out.flush()

    def finish(self, board: Board) -> None:
        pass


class LineView:
    def __init__(self, out: TextIO) -> None:
        self.out = out

    def update(self, board: Board, row: Row) -> None:
        self.out.write(format_line(row) + "\n")
        self.out.flush()

    def finish(self, board: Board) -> None:
        pass


class TtyView:
    """Redraws the whole board in place, at most ``max_hz`` times a second (the last state wins)."""

    def __init__(self, out: TextIO, *, max_hz: float = 10.0) -> None:
        self.out = out
        self._drawn = 0
        self._min_gap = 1.0 / max_hz
        self._last = -1e9
        self._pending = False

    def render(self, board: Board) -> str:
        width = max([6, *(len(c) for c in board.rows)])
        lines = [format_row(row, width) for row in board.rows.values()]
        lines.append(f"{'total':<{width}}  {'':<12} {board.total:>5} people")
        text = cursor_up_lines(self._drawn) + "".join(f"{CLEAR_LINE}{line}\n" for line in lines)
        self._drawn = len(lines)
        return text

    def update(self, board: Board, row: Row) -> None:
        now = time.monotonic()
        if now - self._last < self._min_gap:
            self._pending = True
            return
        self._draw(board, now)

    def tick(self, board: Board) -> None:
        """Draw a postponed update once its time has come (called by the watch loop)."""
        if self._pending and time.monotonic() - self._last >= self._min_gap:
            self._draw(board, time.monotonic())

    def _draw(self, board: Board, now: float) -> None:
        self.out.write(self.render(board))
        self.out.flush()
        self._last, self._pending = now, False

    def finish(self, board: Board) -> None:
        if self._pending or not self._drawn:
            self._draw(board, time.monotonic())
