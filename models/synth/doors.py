"""Door lines of a rendered room and the true crossings of the people who walk through them.

Every door of a room (``Room.doors``: a point 0.4 m inside the wall, where people appear and leave)
gets a counting line parallel to its wall, ``DOOR_LINE_OFFSET_M`` further into the room and
``DOOR_LINE_HALF_M`` either side of the door. A person crosses it when their floor position moves
through the segment between two frames; going away from the wall is ``in``. The image line is the
world segment projected at ``LINE_HEIGHT_M`` (about the middle of a standing person's body, where
their box centre is), with ``in_side`` the side the room's interior projects to, as
``models.track.Line`` takes it. No randomness is used: clips render exactly as before.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from models.synth.camera import FisheyeCamera
from models.synth.room import Room

DOOR_LINE_OFFSET_M = 0.6
"""From the door point (0.4 m inside the wall) to the line, metres."""
DOOR_LINE_HALF_M = 0.9
"""Half the line's length along the wall, metres."""
LINE_HEIGHT_M = 0.85
"""Height above the floor at which the line is projected into the image, metres."""


@dataclass(frozen=True)
class DoorLine:
    """A door's counting line on the floor: ``a`` -> ``b`` (metres), ``inward`` the unit normal into the room."""

    id: str
    a: tuple[float, float]
    b: tuple[float, float]
    inward: tuple[float, float]


def door_lines(room: Room) -> list[DoorLine]:
    """One line per door of ``room``, ids ``door0``, ``door1``, ... in ``room.doors`` order."""
    lo, hi = room.lo, room.hi
    out = []
    for k, (x, y) in enumerate(room.doors):
        gaps = [x - lo[0], hi[0] - x, y - lo[1], hi[1] - y]  # distance to the walls x0, x1, y0, y1
        wall = int(np.argmin(gaps))
        nx, ny = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)][wall]
        cx, cy = x + nx * DOOR_LINE_OFFSET_M, y + ny * DOOR_LINE_OFFSET_M
        tx, ty = -ny, nx
        a = (cx - tx * DOOR_LINE_HALF_M, cy - ty * DOOR_LINE_HALF_M)
        b = (cx + tx * DOOR_LINE_HALF_M, cy + ty * DOOR_LINE_HALF_M)
        out.append(DoorLine(f"door{k}", a, b, (nx, ny)))
    return out


def image_line(cam: FisheyeCamera, line: DoorLine) -> dict[str, Any]:
    """The line as seen in the image: ``{"id", "points": [[x1, y1], [x2, y2]], "in_side", "world"}``
    (pixels; ``in_side`` ``"left"``/``"right"`` looking from the first point to the second, y down)."""
    ends = np.array([[*line.a, LINE_HEIGHT_M], [*line.b, LINE_HEIGHT_M]])
    mid = (ends[0] + ends[1]) / 2
    inside = mid + np.array([line.inward[0], line.inward[1], 0.0]) * 0.5
    uv, _, _ = cam.project(np.vstack([ends, inside[None]]))
    (x1, y1), (x2, y2), (px, py) = uv.tolist()
    right = (x2 - x1) * (py - y1) - (y2 - y1) * (px - x1) > 0
    return {
        "id": line.id,
        "points": [[round(x1, 2), round(y1, 2)], [round(x2, 2), round(y2, 2)]],
        "in_side": "right" if right else "left",
        "world_m": [[round(v, 3) for v in line.a], [round(v, 3) for v in line.b]],
    }


def _segments_cross(p: np.ndarray, q: np.ndarray, a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Whether the step ``p`` -> ``q`` passes through the segment ``a`` -> ``b`` (all metres)."""
    r = np.subtract(b, a)
    s = q - p
    denom = r[0] * s[1] - r[1] * s[0]
    if denom == 0:
        return False
    d = p - np.asarray(a)
    t = (d[0] * s[1] - d[1] * s[0]) / denom
    u = (d[0] * r[1] - d[1] * r[0]) / denom
    return bool(0.0 <= t <= 1.0 and 0.0 < u <= 1.0)


class CrossingRecorder:
    """Follows people's floor positions frame by frame and reports their door-line crossings."""

    def __init__(self, lines: list[DoorLine]) -> None:
        self.lines = lines
        self._last: dict[int, np.ndarray] = {}

    def step(self, positions: dict[int, tuple[float, float]]) -> list[dict[str, Any]]:
        """Feed one frame's ``{person_id: (x, y)}`` (metres) -> ``[{"line", "person_id", "direction"}]``."""
        out = []
        for pid, xy in positions.items():
            q = np.asarray(xy, dtype=np.float64)
            p = self._last.get(pid)
            if p is not None:
                for line in self.lines:
                    if _segments_cross(p, q, line.a, line.b):
                        towards = float(np.dot(q - p, line.inward))
                        out.append({"line": line.id, "person_id": int(pid),
                                    "direction": "in" if towards > 0 else "out"})  # fmt: skip
            self._last[pid] = q
        for pid in [k for k in self._last if k not in positions]:
            del self._last[pid]
        return out
