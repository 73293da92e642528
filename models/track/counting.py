"""Door lines with in/out counts and zones with dwell times, fed with tracked box centres.

Both take, per frame, the ids ``[K]`` and centres ``[K, 2]`` (pixels) of the confirmed tracks seen in
that frame (``models.track.TrackResult.ids`` / ``.boxes[:, :2]``).

**Lines.** ``Line(id, (x1, y1), (x2, y2), in_side)``: a two-point segment; ``in_side`` is the side,
``"left"`` or ``"right"`` as seen on the image (x right, y down) when looking from the first point to
the second, that counts as inside. A track's side only changes once its centre is more than
``hysteresis`` pixels from the line, so a centre jittering on the line never counts; a crossing counts
when the path from the last point where the track was settled on one side to the first settled
point on the other side passes through the segment, taken ``end_margin`` of its length longer at
each end (going round its end does not count). A track hidden while it crosses counts when it is
seen again on the other side. A track that ends on the line, last seen in the dead band past it,
counts once it has not been seen for ``vanish_after`` updates, and one first seen in the dead band
counts from there when it settles on the other side (people leave and enter the view at doors, and
are often boxed last or first a pixel or two past the line).

**Zones.** ``Zone(id, polygon=[(x, y), ...])`` or ``Zone(id, circle=(cx, cy, r))``: the tracks whose
centre is inside; each one's dwell time (seconds since it came in) and, when a track leaves or has
not been seen for ``exit_after_s`` seconds, a completed ``Visit``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from matplotlib.path import Path as _Path

Array = np.ndarray
Point = tuple[float, float]


@dataclass(frozen=True)
class Line:
    """A counting line: segment ``p1`` -> ``p2`` in pixels, ``in_side`` as seen on the image."""

    id: str
    p1: Point
    p2: Point
    in_side: Literal["left", "right"] = "right"

    def __post_init__(self) -> None:
        if np.hypot(self.p2[0] - self.p1[0], self.p2[1] - self.p1[1]) <= 0:
            raise ValueError(f"line {self.id!r} has zero length")
        if self.in_side not in ("left", "right"):
            raise ValueError(f"line {self.id!r}: in_side must be 'left' or 'right', got {self.in_side!r}")

    def signed_distance(self, xy: Array) -> Array:
        """Distance of ``[K, 2]`` points from the line's infinite extension -> ``[K]`` pixels,
        positive on the ``in`` side."""
        (x1, y1), (x2, y2) = self.p1, self.p2
        dx, dy = x2 - x1, y2 - y1
        right = (dx * (xy[:, 1] - y1) - dy * (xy[:, 0] - x1)) / np.hypot(dx, dy)  # y down: > 0 is right
        return right if self.in_side == "right" else -right

    def crosses(self, a: Point, b: Point, margin: float = 0.0) -> bool:
        """Whether the path ``a`` -> ``b`` (pixels) passes through the segment (end points included),
        the segment taken ``margin`` of its length longer at each end."""
        (x1, y1), (x2, y2) = self.p1, self.p2
        rx, ry = x2 - x1, y2 - y1
        sx, sy = b[0] - a[0], b[1] - a[1]
        denom = rx * sy - ry * sx
        if denom == 0:
            return False
        qx, qy = a[0] - x1, a[1] - y1
        t = (qx * sy - qy * sx) / denom  # along the line
        u = (qx * ry - qy * rx) / denom  # along the path
        return -margin <= t <= 1.0 + margin and 0.0 <= u <= 1.0


@dataclass(frozen=True)
class Crossing:
    """One counted crossing: ``direction`` ``"in"`` or ``"out"``, at ``frame`` / ``time_s`` seconds."""

    line: str
    track_id: int
    direction: Literal["in", "out"]
    frame: int
    time_s: float


@dataclass
class LineCounter:
    """In/out totals of one line; ``update`` once per frame.

    ``min_frames``: a track must be seen this many updates on the new side (beyond the dead band)
    before its crossing counts, so a centre that jumps over the band for a frame never counts.
    ``end_margin``: the segment counts as this share of its length longer at each end, since a
    box's centre is not the person's feet: someone walking through a doorway close to its jamb may
    pass just beyond the end of the line drawn on the floor (0.1 found 64 of 64 true crossings
    of four development clips with jittered true boxes, against 56 with 0).
    ``forget_after`` frames without seeing a track drop its side (a new track id starts unsettled).

    Tracks that end or begin on the line (a door is where people leave and enter the view, and
    where the detector loses them), which the dead band alone would never count:

    * ``vanish_after``: a track last seen inside the dead band but past the line from its settled
      side, and then not seen for this many updates, counts as having crossed (counted that many
      updates late): someone walking out of a door is often last boxed a pixel or two past the line,
      before the box's centre leaves the band. 0: off. Once only: the track's side is then the new
      one, so if it comes back and walks away on the old side, that counts as a crossing back.
      3 rather than 0 found 57 rather than 56 of 64 true crossings of the development clips with
      the shipped detector, with no extra one, and the same 64/64 on jittered truth; 1 (any
      missed frame) counted 12 extra crossings on jittered truth (a track missed for a frame on
      the line and seen again).
    * a track whose first points lie in the dead band on one side of the line and which then
      settles on the other side counts as having crossed from its first point (someone who comes
      in and is first boxed on the line): 56 rather than 55 of 64 on the development clips, no
      extra crossing.
    """

    line: Line
    hysteresis: float = 6.0
    min_frames: int = 1
    end_margin: float = 0.1
    forget_after: int = 300
    vanish_after: int = 3
    total_in: int = 0
    total_out: int = 0
    _side: dict[int, int] = field(default_factory=dict)  # track id -> +1 in / -1 out
    _anchor: dict[int, Point] = field(default_factory=dict)  # last settled centre
    _seen: dict[int, int] = field(default_factory=dict)
    _pending: dict[int, tuple[int, int, Point]] = field(default_factory=dict)  # side, updates, first point
    _last: dict[int, tuple[Point, float]] = field(default_factory=dict)  # last centre, signed distance
    _entry: dict[int, tuple[int, Point]] = field(default_factory=dict)  # unsettled: band side, first point
    _frame: int = -1

    def _count(self, tid: int, side: int, frame: int, t: float, out: list[Crossing]) -> None:
        direction: Literal["in", "out"] = "in" if side > 0 else "out"
        if side > 0:
            self.total_in += 1
        else:
            self.total_out += 1
        out.append(Crossing(self.line.id, int(tid), direction, frame, t))

    def _band_exit(self, tid: int, frame: int, t: float, out: list[Crossing]) -> None:
        """Count ``tid``'s crossing if it was last seen in the dead band past the line from its side."""
        side = self._side.get(tid)
        last = self._last.get(tid)
        if side is None or last is None:
            return
        point, d = last
        past = d != 0 and (1 if d > 0 else -1) != side and abs(d) <= self.hysteresis
        if past and self.line.crosses(self._anchor[tid], point, self.end_margin):
            self._count(tid, -side, frame, t, out)
            self._side[tid] = -side
            self._anchor[tid] = point

    def update(self, ids: Array, xy: Array, time_s: float | None = None) -> list[Crossing]:
        """Feed one frame: ``[K]`` track ids and ``[K, 2]`` centres -> the crossings it completed."""
        self._frame += 1
        frame = self._frame
        t = float(frame) if time_s is None else float(time_s)
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        dist = self.line.signed_distance(xy)
        out: list[Crossing] = []
        id_list = [int(i) for i in np.asarray(ids).tolist()]
        if self.vanish_after > 0:
            present = set(id_list)
            for tid in [k for k, f in self._seen.items() if frame - f == self.vanish_after]:
                if tid not in present:
                    self._band_exit(tid, frame, t, out)
        for tid, point, d in zip(id_list, xy.tolist(), dist.tolist(), strict=True):
            p = (float(point[0]), float(point[1]))
            self._seen[tid] = frame
            self._last[tid] = (p, d)
            if abs(d) <= self.hysteresis:
                if tid not in self._side and d != 0:
                    self._entry.setdefault(tid, (1 if d > 0 else -1, p))
                continue  # in the dead band: no decision
            side = 1 if d > 0 else -1
            before = self._side.get(tid)
            if before is None:
                entry = self._entry.pop(tid, None)
                if entry is not None and entry[0] != side and self.line.crosses(entry[1], p, self.end_margin):
                    self._count(tid, side, frame, t, out)
            if before is not None and side != before:
                pending_side, seen, first = self._pending.get(tid, (side, 0, p))
                if pending_side != side:
                    seen, first = 0, p
                seen += 1
                if seen < self.min_frames:
                    self._pending[tid] = (side, seen, first)
                    continue  # not settled on the new side yet
                self._pending.pop(tid, None)
                if self.line.crosses(self._anchor[tid], first, self.end_margin):
                    self._count(tid, side, frame, t, out)
            else:
                self._pending.pop(tid, None)
            self._side[tid] = side
            self._anchor[tid] = p
        for tid in [k for k, f in self._seen.items() if frame - f > self.forget_after]:
            for table in (self._side, self._anchor, self._seen, self._pending, self._last, self._entry):
                table.pop(tid, None)
        return out


@dataclass(frozen=True)
class Zone:
    """A named region: a polygon ``[(x, y), ...]`` (3 or more points) or a circle ``(cx, cy, r)``, pixels."""

    id: str
    polygon: tuple[Point, ...] | None = None
    circle: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if (self.polygon is None) == (self.circle is None):
            raise ValueError(f"zone {self.id!r}: give exactly one of polygon and circle")
        if self.polygon is not None and len(self.polygon) < 3:
            raise ValueError(f"zone {self.id!r}: a polygon needs at least 3 points")
        if self.circle is not None and self.circle[2] <= 0:
            raise ValueError(f"zone {self.id!r}: the circle's radius must be positive")

    def contains(self, xy: Array) -> Array:
        """``[K, 2]`` pixel points -> ``[K]`` bool, inside the zone."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.circle is not None:
            cx, cy, r = self.circle
            return np.asarray(np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) <= r)
        assert self.polygon is not None
        return np.asarray(_Path(np.asarray(self.polygon, dtype=np.float64)).contains_points(xy), dtype=bool)


@dataclass(frozen=True)
class Visit:
    """A completed stay in a zone: entered at ``enter_s``, last seen inside at ``exit_s`` (seconds)."""

    zone: str
    track_id: int
    enter_s: float
    exit_s: float

    @property
    def duration_s(self) -> float:
        return self.exit_s - self.enter_s


@dataclass(frozen=True)
class ZoneState:
    """A zone's figures at one frame: ``count`` tracks inside, their dwell times (seconds)."""

    zone: str
    count: int
    track_ids: tuple[int, ...]
    dwell_s: tuple[float, ...]

    @property
    def mean_dwell_s(self) -> float:
        return float(np.mean(self.dwell_s)) if self.dwell_s else 0.0

    @property
    def max_dwell_s(self) -> float:
        return float(max(self.dwell_s)) if self.dwell_s else 0.0


@dataclass
class ZoneCounter:
    """Who is in one zone and for how long; ``update`` once per frame with the frame's time.

    A track counts as inside from the first frame its centre is inside until it is seen outside or
    has not been seen for ``exit_after_s`` seconds; the visit then ends at the last time seen inside.
    """

    zone: Zone
    exit_after_s: float = 2.0
    visits: list[Visit] = field(default_factory=list)
    _enter: dict[int, float] = field(default_factory=dict)
    _last_inside: dict[int, float] = field(default_factory=dict)

    def update(self, ids: Array, xy: Array, time_s: float) -> tuple[ZoneState, list[Visit]]:
        """Feed one frame: ``[K]`` track ids, ``[K, 2]`` centres, the frame's time in seconds ->
        the zone's state and the visits that ended in this frame."""
        ids_list = [int(i) for i in np.asarray(ids).tolist()]
        inside = self.zone.contains(xy) if ids_list else np.zeros(0, dtype=bool)
        ended: list[Visit] = []
        seen = set()
        for tid, is_in in zip(ids_list, inside.tolist(), strict=True):
            seen.add(tid)
            if is_in:
                self._enter.setdefault(tid, time_s)
                self._last_inside[tid] = time_s
            elif tid in self._enter:
                ended.append(self._end(tid))
        for tid in [
            k for k in self._enter if k not in seen and time_s - self._last_inside[k] > self.exit_after_s
        ]:
            ended.append(self._end(tid))
        self.visits.extend(ended)
        current = sorted(self._enter)
        state = ZoneState(
            self.zone.id,
            len(current),
            tuple(current),
            tuple(time_s - self._enter[k] for k in current),
        )
        return state, ended

    def _end(self, tid: int) -> Visit:
        visit = Visit(self.zone.id, tid, self._enter.pop(tid), self._last_inside.pop(tid))
        return visit
