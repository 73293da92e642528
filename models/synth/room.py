"""The room: a box of floor, walls and ceiling with procedural textures (doors, windows, boards,
posters), its furniture, and the per-pixel remap that paints it into the fisheye image.

Metres, world frame, floor at ``Z = 0``; the room spans ``lo`` .. ``hi``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from models.synth import textures as tx
from models.synth.body import CLOTH_COLOURS, SPLIT, CapsuleSpecs
from models.synth.camera import FisheyeCamera
from models.synth.lighting import Lights, shade
from models.synth.mesh import QuadSoup, boxes, yaw_axes

WALLS = ("wall_x0", "wall_x1", "wall_y0", "wall_y1")
WALL_PPM_FACTOR = 0.7  # walls and ceiling get coarser textures than the floor
STYLES = ("meeting", "office", "lounge", "cafeteria", "hall")

WOODS = np.array([[0.25, 0.42, 0.62], [0.35, 0.55, 0.72], [0.18, 0.30, 0.45], [0.55, 0.68, 0.78]])
LAMINATES = np.array([[0.92, 0.92, 0.92], [0.75, 0.75, 0.74], [0.30, 0.30, 0.30], [0.85, 0.88, 0.90]])
FABRICS = np.array(
    [[0.20, 0.20, 0.55], [0.45, 0.25, 0.15], [0.25, 0.25, 0.25], [0.40, 0.40, 0.42], [0.15, 0.35, 0.20],
     [0.10, 0.10, 0.12], [0.55, 0.45, 0.30], [0.20, 0.15, 0.45]]
)  # fmt: skip
METALS = np.array([[0.55, 0.55, 0.55], [0.15, 0.15, 0.15], [0.75, 0.75, 0.75]])
BRIGHTS = np.array(
    [[0.2, 0.2, 0.85], [0.8, 0.4, 0.1], [0.1, 0.75, 0.9], [0.9, 0.9, 0.9], [0.6, 0.2, 0.2], [0.2, 0.6, 0.2]]
)


@dataclass
class Box:
    """A furniture block: centre (m), yaw (rad), half extents (m), BGR albedo [0, 1]."""

    centre: np.ndarray
    yaw: float
    half: np.ndarray
    colour: np.ndarray
    subdiv: int = 1
    books: bool = False
    emission: float = 0.0


@dataclass
class Seat:
    """A chair seat (or sofa place) people can sit on: centre (m), facing yaw (rad), height (m)."""

    x: float
    y: float
    yaw: float
    height: float
    taken: bool = False


@dataclass
class Room:
    lo: np.ndarray
    hi: np.ndarray
    ppm: float  # texture pixels per metre of the floor and ceiling
    textures: dict[str, np.ndarray]
    doors: list[tuple[float, float]]
    boxes: list[Box] = field(default_factory=list)
    props: CapsuleSpecs = field(default_factory=CapsuleSpecs.new)
    seats: list[Seat] = field(default_factory=list)
    sofas: list[tuple[float, float, float, float]] = field(default_factory=list)  # x, y, yaw, seat h
    obstacles: list[tuple[float, float, float, float]] = field(default_factory=list)  # x0, y0, x1, y1
    glossy: float = 0.0
    style: str = "meeting"
    wall_ppm: float = 0.0  # texture pixels per metre of the walls (seen foreshortened near the rim)

    def is_free(self, x0: float, y0: float, x1: float, y1: float, margin: float = 0.1) -> bool:
        """Whether the floor rectangle lies in the room and clear of furniture (with ``margin`` m)."""
        if (
            x0 < self.lo[0] + 0.05
            or y0 < self.lo[1] + 0.05
            or x1 > self.hi[0] - 0.05
            or y1 > self.hi[1] - 0.05
        ):
            return False
        return all(
            x1 + margin <= a0 or x0 - margin >= a1 or y1 + margin <= b0 or y0 - margin >= b1
            for a0, b0, a1, b1 in self.obstacles
        )


def _colour(rng: np.random.Generator, palette: np.ndarray, jitter: float = 0.08) -> np.ndarray:
    c = palette[rng.integers(len(palette))] * rng.uniform(1 - jitter, 1 + jitter, 3)
    return np.clip(c, 0.02, 1.0)


def _wall_features(
    rng: np.random.Generator, img: np.ndarray, ppm: float, height: float, door: bool
) -> list[float]:
    """Draw doors, windows, boards and posters on a wall texture; returns door centres (m along the wall)."""
    w = img.shape[1]
    length = w / ppm
    used: list[tuple[float, float]] = []
    doors: list[float] = []

    def place(width: float) -> float | None:
        for _ in range(12):
            u0 = rng.uniform(0.2, max(0.21, length - width - 0.2))
            if u0 + width > length - 0.1:
                continue
            if all(u0 + width + 0.2 < a or u0 > b + 0.2 for a, b in used):
                used.append((u0, u0 + width))
                return u0
        return None

    def rect(
        u0: float, z_top: float, width: float, z_bottom: float, colour: np.ndarray, frame: float = 0.0
    ) -> tuple[int, int, int, int]:
        x0, x1 = int(u0 * ppm), int((u0 + width) * ppm)
        y0, y1 = int((height - z_top) * ppm), int((height - z_bottom) * ppm)
        if frame > 0:
            f = max(1, int(frame * ppm))
            edge = tuple(float(c) * 255 * 0.5 for c in colour)
            cv2.rectangle(img, (x0 - f, y0 - f), (x1 + f, y1 + f), edge, -1)
        cv2.rectangle(img, (x0, y0), (x1, y1), tuple(float(c) * 255 for c in colour), -1)
        return x0, y0, x1, y1

    if door:
        for _ in range(int(rng.integers(1, 3))):
            dw = rng.uniform(0.85, 1.0) * (2 if rng.random() < 0.2 else 1)
            u0 = place(dw)
            if u0 is not None:
                col = _colour(rng, np.concatenate([WOODS, LAMINATES]))
                x0, y0, x1, y1 = rect(u0, 2.05, dw, 0.0, col, frame=0.04)
                hy = int((height - 1.05) * ppm)
                hx = x1 - max(2, int(0.1 * ppm))
                cv2.line(
                    img, (hx, hy), (hx - max(1, int(0.12 * ppm)), hy), (40, 40, 40), max(1, int(0.025 * ppm))
                )
                doors.append(u0 + dw / 2)
    for _ in range(int(rng.integers(0, 4))):
        kind = rng.choice(["window", "board", "poster", "screen", "people"], p=[0.35, 0.2, 0.2, 0.1, 0.15])
        if kind == "window":
            ww = rng.uniform(0.8, 2.5)
            u0 = place(ww)
            if u0 is None:
                continue
            sky = np.array([0.95, 0.9, 0.8]) * rng.uniform(0.85, 1.0)
            x0, y0, x1, y1 = rect(u0, min(height - 0.2, 2.3), ww, 0.9, sky, frame=0.05)
            outside = (tx.noise(rng, y1 - y0 + 1, x1 - x0 + 1, ppm * 0.5, 2) * 30 + 225).clip(0, 255)
            img[y0 : y1 + 1, x0 : x1 + 1] = (
                img[y0 : y1 + 1, x0 : x1 + 1] * 0.6 + outside[..., None] * 0.4
            ).astype(np.uint8)
            for k in range(1, int(ww / 0.8) + 1):
                xm = x0 + int(k * (x1 - x0) / (int(ww / 0.8) + 1))
                cv2.line(img, (xm, y0), (xm, y1), (90, 90, 90), max(1, int(0.03 * ppm)))
        elif kind == "board":
            bw = rng.uniform(1.2, 2.4)
            u0 = place(bw)
            if u0 is not None:
                x0, y0, x1, y1 = rect(u0, 2.0, bw, 0.95, np.array([0.96, 0.96, 0.95]), frame=0.02)
                for _ in range(int(rng.integers(0, 8))):  # scribbles
                    p0 = (int(rng.uniform(x0, x1)), int(rng.uniform(y0, y1)))
                    p1 = (
                        p0[0] + int(rng.uniform(-0.3, 0.3) * ppm),
                        p0[1] + int(rng.uniform(-0.05, 0.05) * ppm),
                    )
                    cv2.line(img, p0, p1, tuple(int(c) for c in rng.integers(0, 150, 3)), 1)
        elif kind == "poster":
            pw = rng.uniform(0.5, 1.2)
            u0 = place(pw)
            if u0 is not None:
                x0, y0, x1, y1 = rect(
                    u0, 1.9, pw, 1.9 - pw * rng.uniform(0.9, 1.5), _colour(rng, CLOTH_COLOURS, 0.2)
                )
                for _ in range(4):
                    a = (int(rng.uniform(x0, x1)), int(rng.uniform(y0, y1)))
                    b = (int(rng.uniform(x0, x1)), int(rng.uniform(y0, y1)))
                    cv2.rectangle(img, a, b, tuple(int(c) for c in rng.integers(0, 255, 3)), -1)
        else:  # a projection screen (maybe showing people) or a poster of people: distractors
            sw = rng.uniform(1.2, 2.6) if kind == "screen" else rng.uniform(0.6, 1.4)
            u0 = place(sw)
            if u0 is None:
                continue
            top = min(height - 0.1, 2.5)
            x0, y0, x1, y1 = rect(u0, top, sw, top - sw * 0.65, np.array([0.97, 0.97, 0.97]), frame=0.02)
            if kind == "people" or rng.random() < 0.6:
                tx.draw_person_picture(img, x0 + 2, y0 + 2, x1 - 2, y1 - 2, rng)
    return doors


def sample_room(rng: np.random.Generator, ppm: float, camera_height: float, style: str | None = None) -> Room:
    """A random rectangular room around the origin, ``camera_height`` m tall (to the lens)."""
    style = style or str(rng.choice(STYLES, p=[0.27, 0.18, 0.13, 0.17, 0.25]))
    big = style == "hall"
    width = rng.uniform(10, 40) if big else rng.uniform(4.5, 12)
    depth = rng.uniform(10, 40) if big else rng.uniform(4.5, 12)
    height = camera_height + rng.uniform(0.03, 0.4)
    off = rng.uniform(-0.25, 0.25, 2) * np.array([width, depth])
    lo = np.array([-width / 2 + off[0], -depth / 2 + off[1], 0.0])
    hi = np.array([width / 2 + off[0], depth / 2 + off[1], height])
    ppm = min(ppm, 1100 / max(width, depth))
    kind = str(
        rng.choice(tx.FLOOR_KINDS, p=[0.35, 0.2, 0.15, 0.18, 0.12] if not big else [0.2, 0.2, 0.1, 0.4, 0.1])
    )
    textures = {
        "floor": tx.floor_texture(rng, kind, width, depth, ppm),
        "ceiling": tx.ceiling_texture(rng, width, depth, ppm * WALL_PPM_FACTOR),
    }
    paint = _colour(rng, tx.WALL_PAINTS, 0.04)
    door_walls = set(rng.choice(4, size=int(rng.integers(1, 3)), replace=False).tolist())
    doors: list[tuple[float, float]] = []
    for i, name in enumerate(WALLS):
        length = depth if name in ("wall_x0", "wall_x1") else width
        img = tx.wall_texture(
            rng,
            length,
            height,
            ppm * WALL_PPM_FACTOR,
            paint if rng.random() < 0.8 else _colour(rng, tx.WALL_PAINTS, 0.1),
        )
        for u in _wall_features(rng, img, ppm * WALL_PPM_FACTOR, height, i in door_walls):
            if name == "wall_x0":
                doors.append((lo[0] + 0.4, lo[1] + u))
            elif name == "wall_x1":
                doors.append((hi[0] - 0.4, lo[1] + u))
            elif name == "wall_y0":
                doors.append((lo[0] + u, lo[1] + 0.4))
            else:
                doors.append((lo[0] + u, hi[1] - 0.4))
        textures[name] = img
    if not doors:
        doors.append((lo[0] + 0.4, (lo[1] + hi[1]) / 2))
    room = Room(
        lo=lo, hi=hi, ppm=ppm, textures=textures, doors=doors, style=style, wall_ppm=ppm * WALL_PPM_FACTOR
    )
    room.glossy = (
        float(rng.uniform(0.08, 0.25))
        if kind in ("tiles", "linoleum", "wood") and rng.random() < 0.35
        else 0.0
    )
    _decals(rng, room)
    furnish(rng, room)
    add_clutter(rng, room)
    _furniture_shadows(room)
    return room


def _decals(rng: np.random.Generator, room: Room) -> None:
    """Rugs, carpet runners and floor markings, painted into the floor texture."""
    tex = room.textures["floor"]
    h, w = tex.shape[:2]
    for _ in range(int(rng.integers(0, 3))):
        rw, rd = rng.uniform(1.0, 4.0), rng.uniform(0.8, 3.0)
        if room.style == "hall" and rng.random() < 0.5:
            rw, rd = rng.uniform(5, 12), rng.uniform(1.5, 2.5)
        if rng.random() < 0.5:
            rw, rd = rd, rw
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        x0, x1 = int(max(0, cx - rw * room.ppm / 2)), int(min(w, cx + rw * room.ppm / 2))
        y0, y1 = int(max(0, cy - rd * room.ppm / 2)), int(min(h, cy + rd * room.ppm / 2))
        if x1 - x0 < 2 or y1 - y0 < 2:
            continue
        colour = _colour(rng, np.concatenate([FABRICS, BRIGHTS[:3] * 0.8]), 0.15)
        fine = 1 + 0.06 * tx.grain(rng, y1 - y0, x1 - x0)[..., None]
        tex[y0:y1, x0:x1] = np.clip(colour * 255 * fine, 0, 255).astype(np.uint8)
        if rng.random() < 0.5:  # a border
            b = max(1, int(0.08 * room.ppm))
            cv2.rectangle(
                tex, (x0 + b, y0 + b), (x1 - b, y1 - b), tuple(float(c) * 160 for c in colour[::-1]), b
            )


def _furniture_shadows(room: Room) -> None:
    """Soft contact shadows under furniture, darkened into the floor texture."""
    tex = room.textures["floor"]
    h, w = tex.shape[:2]
    scale = 0.25
    mask: np.ndarray = np.zeros((max(1, int(h * scale)), max(1, int(w * scale))), np.float32)
    for b in room.boxes:
        if b.half[0] * b.half[1] < 0.02 or b.centre[2] - b.half[2] > 0.9:
            continue
        axes = yaw_axes(np.array([b.yaw]))[0]
        corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], float) * b.half[:2]
        pts = b.centre[:2] + corners @ axes[:2, :2].T
        pix = ((pts - room.lo[:2]) * room.ppm * scale).astype(np.int32)
        cv2.fillConvexPoly(mask, pix, 0.45 if b.centre[2] - b.half[2] < 0.05 else 0.3)
    k = max(3, int(0.25 * room.ppm * scale) | 1)
    mask = cv2.GaussianBlur(mask, (0, 0), k)
    mask = cv2.resize(mask, (w, h), interpolation=cv2.INTER_LINEAR)
    room.textures["floor"] = (tex * (1 - np.clip(mask, 0, 0.6))[..., None]).astype(np.uint8)


def _add_box(room: Room, cx, cy, z0, z1, hx, hy, yaw, colour, **kw) -> None:
    room.boxes.append(
        Box(np.array([cx, cy, (z0 + z1) / 2]), yaw, np.array([hx, hy, (z1 - z0) / 2]), colour, **kw)
    )


def _rot(yaw: float, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x - s * y, s * x + c * y


def add_chair(
    rng: np.random.Generator, room: Room, x: float, y: float, yaw: float, colour: np.ndarray, legs: np.ndarray
) -> None:
    """A chair at ``(x, y)`` whose sitter faces ``yaw``."""
    seat_h = rng.uniform(0.42, 0.48)
    s = rng.uniform(0.2, 0.25)
    _add_box(room, x, y, seat_h - 0.06, seat_h, s, s, yaw, colour, subdiv=2)
    bx, by = _rot(yaw, -s + 0.03, 0)
    tilt_back = rng.uniform(0.35, 0.5)
    _add_box(room, x + bx, y + by, seat_h + 0.05, seat_h + tilt_back, 0.03, s * 0.95, yaw, colour, subdiv=2)
    for lx, ly in (
        (s - 0.03, s - 0.03),
        (s - 0.03, -s + 0.03),
        (-s + 0.03, s - 0.03),
        (-s + 0.03, -s + 0.03),
    ):
        dx, dy = _rot(yaw, lx, ly)
        _add_box(room, x + dx, y + dy, 0.0, seat_h - 0.06, 0.015, 0.015, yaw, legs)
    room.seats.append(Seat(x, y, yaw, seat_h))
    room.obstacles.append((x - s, y - s, x + s, y + s))


def _table(rng: np.random.Generator, room: Room, cx: float, cy: float, length: float, width: float, yaw: float,
           chairs: bool = True, height: float | None = None) -> None:  # fmt: skip
    top_h = height or rng.uniform(0.71, 0.76)
    top_c = _colour(rng, np.concatenate([WOODS, LAMINATES]))
    legs = _colour(rng, METALS)
    _add_box(room, cx, cy, top_h - 0.04, top_h, length / 2, width / 2, yaw, top_c, subdiv=3)
    for sx in (-1, 1):
        for sy in (-1, 1):
            dx, dy = _rot(yaw, sx * (length / 2 - 0.06), sy * (width / 2 - 0.06))
            _add_box(room, cx + dx, cy + dy, 0.0, top_h - 0.04, 0.025, 0.025, yaw, legs)
    # things on the table: papers, laptops, cups, boxes
    for _ in range(int(rng.integers(0, 2 + int(length * 1.5)))):
        px, py = rng.uniform(-0.45, 0.45) * length, rng.uniform(-0.4, 0.4) * width
        dx, dy = _rot(yaw, px, py)
        kind = rng.random()
        iyaw = yaw + rng.normal(0, 0.3)
        if kind < 0.4:
            _add_box(
                room,
                cx + dx,
                cy + dy,
                top_h,
                top_h + 0.005,
                0.105,
                0.148,
                iyaw,
                np.array([0.93, 0.94, 0.95]) * rng.uniform(0.9, 1.0),
            )
        elif kind < 0.65:
            lc = _colour(rng, METALS)
            _add_box(room, cx + dx, cy + dy, top_h, top_h + 0.02, 0.17, 0.12, iyaw, lc)
            ox, oy = _rot(iyaw, 0.0, 0.12)
            _add_box(
                room,
                cx + dx + ox,
                cy + dy + oy,
                top_h + 0.02,
                top_h + 0.24,
                0.17,
                0.008,
                iyaw,
                lc * 0.6,
                emission=0.3,
            )
        elif kind < 0.85:
            room.props.add([cx + dx, cy + dy, top_h], [cx + dx, cy + dy, top_h + 0.1], 0.04, 0.045, [1, 0, 0],
                           _colour(rng, BRIGHTS), cap=0.1)  # fmt: skip
        else:
            _add_box(
                room,
                cx + dx,
                cy + dy,
                top_h,
                top_h + rng.uniform(0.03, 0.08),
                0.2,
                0.2,
                iyaw,
                np.array([0.45, 0.62, 0.75]) * rng.uniform(0.8, 1.1),
            )
    room.obstacles.append((cx - max(length, width) / 2 * abs(math.cos(yaw)) - width / 2 * abs(math.sin(yaw)),
                           cy - length / 2 * abs(math.sin(yaw)) - width / 2 * abs(math.cos(yaw)),
                           cx + max(length, width) / 2 * abs(math.cos(yaw)) + width / 2 * abs(math.sin(yaw)),
                           cy + length / 2 * abs(math.sin(yaw)) + width / 2 * abs(math.cos(yaw))))  # fmt: skip
    if not chairs:
        return
    chair_c = _colour(rng, np.concatenate([FABRICS, BRIGHTS[[0, 4]] * 0.7]))
    chair_l = _colour(rng, METALS)
    n_long = max(1, int(length / 0.7))
    for side in (-1, 1):
        for k in range(n_long):
            if rng.random() < 0.15:
                continue
            px = (k + 0.5) / n_long * length - length / 2
            py = side * (width / 2 + rng.uniform(0.2, 0.35))
            dx, dy = _rot(yaw, px + rng.normal(0, 0.04), py)
            add_chair(
                rng, room, cx + dx, cy + dy, yaw - side * math.pi / 2 + rng.normal(0, 0.2), chair_c, chair_l
            )
    if rng.random() < 0.5:
        for side in (-1, 1):
            dx, dy = _rot(yaw, side * (length / 2 + 0.3), 0)
            add_chair(
                rng,
                room,
                cx + dx,
                cy + dy,
                yaw + (math.pi if side > 0 else 0.0) + rng.normal(0, 0.2),
                chair_c,
                chair_l,
            )


def _along_wall(
    rng: np.random.Generator, room: Room, depth: float, length: float
) -> tuple[float, float, float] | None:
    """A free spot against a wall for something ``length`` wide and ``depth`` deep: centre and the
    yaw whose +x points into the room."""
    for _ in range(15):
        wall = int(rng.integers(4))
        if wall < 2:
            x = room.lo[0] + depth / 2 + 0.02 if wall == 0 else room.hi[0] - depth / 2 - 0.02
            y = rng.uniform(room.lo[1] + length / 2 + 0.1, room.hi[1] - length / 2 - 0.1)
            yaw = 0.0 if wall == 0 else math.pi
            ext = (x - depth / 2, y - length / 2, x + depth / 2, y + length / 2)
        else:
            y = room.lo[1] + depth / 2 + 0.02 if wall == 2 else room.hi[1] - depth / 2 - 0.02
            x = rng.uniform(room.lo[0] + length / 2 + 0.1, room.hi[0] - length / 2 - 0.1)
            yaw = math.pi / 2 if wall == 2 else -math.pi / 2
            ext = (x - length / 2, y - depth / 2, x + length / 2, y + depth / 2)
        if room.is_free(*ext, margin=0.05) and all(
            math.hypot(x - dx, y - dy) > length / 2 + 0.8 for dx, dy in room.doors
        ):
            room.obstacles.append(ext)
            return x, y, yaw
    return None


def furnish(rng: np.random.Generator, room: Room) -> None:
    """Fill the room with furniture of its style (tables, chairs, desks, sofas, shelves, plants, booths)."""
    w, d = room.hi[0] - room.lo[0], room.hi[1] - room.lo[1]
    area = w * d
    style = room.style

    def free_spot(hx: float, hy: float, tries: int = 20) -> tuple[float, float] | None:
        for _ in range(tries):
            x = (
                rng.uniform(room.lo[0] + hx + 0.6, room.hi[0] - hx - 0.6)
                if w > 2 * hx + 1.3
                else (room.lo[0] + room.hi[0]) / 2
            )
            y = (
                rng.uniform(room.lo[1] + hy + 0.6, room.hi[1] - hy - 0.6)
                if d > 2 * hy + 1.3
                else (room.lo[1] + room.hi[1]) / 2
            )
            if room.is_free(x - hx - 0.6, y - hy - 0.6, x + hx + 0.6, y + hy + 0.6, margin=0.2):
                return x, y
        return None

    # against the walls: shelves, cabinets, desks, sofas
    n_wall = int(rng.integers(1, 3 + int(area / 15)))
    for _ in range(n_wall):
        r = rng.random()
        if r < 0.35:  # shelf or cabinet
            length, depth, height = rng.uniform(0.8, 2.2), rng.uniform(0.35, 0.55), rng.uniform(0.75, 2.1)
            spot = _along_wall(rng, room, depth, length)
            if spot:
                x, y, yaw = spot
                books = height > 1.0 and rng.random() < 0.7
                _add_box(room, x, y, 0, height, depth / 2, length / 2, yaw, _colour(rng, np.concatenate([WOODS, LAMINATES])),
                         subdiv=4 if books else 2, books=books)  # fmt: skip
        elif r < 0.6 or style == "office":  # desk with monitor and chair
            length, depth = rng.uniform(1.1, 1.6), rng.uniform(0.6, 0.8)
            spot = _along_wall(rng, room, depth, length)
            if spot:
                x, y, yaw = spot
                top_h = rng.uniform(0.72, 0.76)
                col = _colour(rng, np.concatenate([WOODS, LAMINATES]))
                _add_box(room, x, y, top_h - 0.03, top_h, depth / 2, length / 2, yaw, col, subdiv=2)
                _add_box(room, x, y, 0, top_h - 0.03, depth / 2 - 0.02, 0.02, yaw, col * 0.8)
                mx, my = _rot(yaw, -depth / 2 + 0.12, rng.uniform(-0.3, 0.3))
                _add_box(
                    room,
                    x + mx,
                    y + my,
                    top_h + 0.1,
                    top_h + 0.45,
                    0.015,
                    0.28,
                    yaw,
                    np.array([0.1, 0.1, 0.1]),
                    emission=0.2,
                )
                cx, cy = _rot(yaw, depth / 2 + 0.3, 0)
                add_chair(
                    rng,
                    room,
                    x + cx,
                    y + cy,
                    yaw + math.pi + rng.normal(0, 0.5),
                    _colour(rng, FABRICS),
                    _colour(rng, METALS),
                )
        elif r < 0.8:  # sofa
            length, depth = rng.uniform(1.6, 2.6), rng.uniform(0.8, 0.95)
            spot = _along_wall(rng, room, depth, length)
            if spot:
                x, y, yaw = spot
                col = _colour(rng, FABRICS)
                _add_box(room, x, y, 0.0, 0.42, depth / 2, length / 2, yaw, col, subdiv=3)
                bx, by = _rot(yaw, -depth / 2 + 0.1, 0)
                _add_box(room, x + bx, y + by, 0.42, 0.8, 0.1, length / 2, yaw, col * 0.95, subdiv=3)
                for side in (-1, 1):
                    ax, ay = _rot(yaw, 0.0, side * (length / 2 - 0.1))
                    _add_box(room, x + ax, y + ay, 0.42, 0.62, depth / 2, 0.1, yaw, col * 0.9, subdiv=2)
                sx, sy = _rot(yaw, 0.08, 0)
                room.sofas.append((x + sx, y + sy, yaw + math.pi / 2, 0.42))
                for k in range(max(1, int(length / 0.7))):
                    ox, oy = _rot(
                        yaw, 0.1, (k + 0.5) / max(1, int(length / 0.7)) * (length - 0.4) - (length - 0.4) / 2
                    )
                    room.seats.append(Seat(x + ox, y + oy, yaw, 0.42))
        else:  # plant or bin
            spot = _along_wall(rng, room, 0.5, 0.5)
            if spot:
                x, y, _ = spot
                _add_box(room, x, y, 0, 0.35, 0.17, 0.17, 0.0, _colour(rng, np.concatenate([METALS, WOODS])))
                if rng.random() < 0.7:
                    room.props.add([x, y, 0.45], [x, y, rng.uniform(0.8, 1.5)], 0.3, 0.25, [1, 0, 0],
                                   np.array([0.12, 0.35, 0.15]) * rng.uniform(0.7, 1.3), cap=0.9)  # fmt: skip
    # the middle of the room
    if style in ("meeting", "office"):
        for _ in range(int(rng.integers(1, 3))):
            length, width = rng.uniform(1.6, 4.5), rng.uniform(0.8, 1.3)
            yaw = rng.choice([0.0, math.pi / 2]) + rng.normal(0, 0.05)
            hx, hy = (length / 2, width / 2) if abs(math.cos(yaw)) > 0.5 else (width / 2, length / 2)
            place = free_spot(hx, hy)
            if place:
                _table(rng, room, place[0], place[1], length, width, yaw)
    elif style == "cafeteria":
        for _ in range(int(rng.integers(3, 4 + int(area / 8)))):
            size = rng.uniform(0.7, 1.4)
            place = free_spot(size / 2 + 0.1, size / 2 + 0.1, 6)
            if place:
                _table(rng, room, place[0], place[1], size, rng.uniform(0.7, 0.9), rng.uniform(0, math.pi))
    elif style == "lounge":
        place = free_spot(0.6, 0.4)
        if place:
            _table(
                rng, room, place[0], place[1], 1.1, 0.6, rng.uniform(0, math.pi), chairs=False, height=0.42
            )
    else:  # hall: exhibition booths, partitions, counters
        for _ in range(int(rng.integers(2, 6 + int(area / 40)))):
            length = rng.uniform(1.5, 4.0)
            yaw = rng.choice([0.0, math.pi / 2])
            hx, hy = (length / 2, 0.05) if yaw == 0 else (0.05, length / 2)
            place = free_spot(hx, hy, 8)
            if place:
                _add_box(
                    room,
                    place[0],
                    place[1],
                    0,
                    rng.uniform(1.0, 2.4),
                    length / 2,
                    0.04,
                    yaw,
                    _colour(rng, BRIGHTS if rng.random() < 0.4 else LAMINATES, 0.15),
                    subdiv=4,
                    books=rng.random() < 0.3,
                )
                room.obstacles.append((place[0] - hx, place[1] - hy, place[0] + hx, place[1] + hy))
        for _ in range(int(rng.integers(1, 4 + int(area / 80)))):
            place = free_spot(0.8, 0.4, 8)
            if place:
                yaw = rng.choice([0.0, math.pi / 2])
                _add_box(
                    room,
                    place[0],
                    place[1],
                    0,
                    1.0,
                    0.8,
                    0.35,
                    yaw,
                    _colour(rng, np.concatenate([BRIGHTS, LAMINATES])),
                    subdiv=3,
                )
                room.obstacles.append((place[0] - 0.8, place[1] - 0.8, place[0] + 0.8, place[1] + 0.8))
        for _ in range(int(rng.integers(0, 2 + int(area / 120)))):
            place = free_spot(0.5, 0.5, 8)
            if place:
                _table(rng, room, place[0], place[1], 0.8, 0.8, 0.0)


def add_clutter(rng: np.random.Generator, room: Room) -> None:
    """Small things on the floor: boxes, bins, bags (never annotated)."""
    area = float((room.hi[0] - room.lo[0]) * (room.hi[1] - room.lo[1]))
    for _ in range(int(rng.integers(0, 3 + int(area / 15)))):
        x = rng.uniform(room.lo[0] + 0.3, room.hi[0] - 0.3)
        y = rng.uniform(room.lo[1] + 0.3, room.hi[1] - 0.3)
        size = rng.uniform(0.15, 0.45)
        if not room.is_free(x - size, y - size, x + size, y + size, margin=0.05):
            continue
        if rng.random() < 0.6:
            colour = _colour(
                rng,
                np.array([[0.45, 0.62, 0.75], [0.1, 0.1, 0.1], [0.6, 0.6, 0.6]])
                if rng.random() < 0.7
                else BRIGHTS,
            )
            _add_box(
                room,
                x,
                y,
                0.0,
                rng.uniform(0.1, 0.6),
                size / 2,
                size / 2 * rng.uniform(0.6, 1.4),
                rng.uniform(0, math.pi),
                colour,
            )
        else:
            room.props.add([x, y, 0.02], [x + rng.uniform(-0.1, 0.1), y + rng.uniform(-0.1, 0.1), size * 0.6], size * 0.5,
                           size * 0.4, np.array([1.0, 0.0, 0.0]), _colour(rng, CLOTH_COLOURS), scale_u=0.5, cap=0.6)  # fmt: skip
        room.obstacles.append((x - size / 2, y - size / 2, x + size / 2, y + size / 2))


def add_clothes_on_chairs(rng: np.random.Generator, room: Room, probability: float) -> None:
    """Distractors: jackets hung over free chairs' backs and bags on seats (never annotated)."""
    for seat in room.seats:
        if seat.taken or rng.random() > probability:
            continue
        c = _colour(rng, CLOTH_COLOURS, 0.1)
        bx, by = _rot(seat.yaw, -0.2, 0)
        top = np.array([seat.x + bx, seat.y + by, seat.height + 0.45])
        fx, fy = _rot(seat.yaw, 1.0, 0)
        room.props.add(top - np.array([fx, fy, 0]) * 0.06, top + np.array([0, 0, -0.5]) - np.array([fx, fy, 0]) * 0.08,
                       0.2, 0.22, np.array([fx, fy, 0.0]), c, scale_u=0.25, cap=0.3, c2=c * 0.7, pattern=SPLIT, param=0.2)  # fmt: skip
        if rng.random() < 0.5:
            room.props.add([seat.x, seat.y, seat.height + 0.02], [seat.x + fx * 0.15, seat.y + fy * 0.15, seat.height + 0.05],
                           0.16, 0.14, np.array([0, 0, 1.0]), _colour(rng, CLOTH_COLOURS), scale_u=0.35, cap=0.6)  # fmt: skip


def furniture_soup(room: Room, rng: np.random.Generator) -> QuadSoup:
    """Tessellate the room's boxes (props are capsules; the scene adds them with the people)."""
    parts = []
    by_subdiv: dict[int, list[Box]] = {}
    for b in room.boxes:
        n = b.subdiv
        if not b.books and float(b.half.min()) > 0.03:
            n = max(n, min(6, math.ceil(2 * float(b.half.max()) / 0.45)))
        by_subdiv.setdefault(n, []).append(b)
    for n, group in by_subdiv.items():
        centre = np.stack([b.centre for b in group])
        axes = yaw_axes(np.array([b.yaw for b in group]))
        half = np.stack([b.half for b in group])
        verts, normals, face = boxes(centre, axes, half, n)
        k, q = verts.shape[:2]
        albedo = np.repeat(np.stack([b.colour for b in group])[:, None, :], q, axis=1)
        albedo = albedo * rng.uniform(0.975, 1.025, (k, q, 1))
        for i, b in enumerate(group):
            if b.books:
                front = (face == 0) | (face == 1)
                palette = np.concatenate([CLOTH_COLOURS, BRIGHTS])
                albedo[i, front] = palette[rng.integers(len(palette), size=int(front.sum()))] * 0.8
        emission = np.repeat(np.array([b.emission for b in group], np.float32)[:, None], q, axis=1)
        parts.append(QuadSoup(verts.reshape(-1, 4, 3), normals.reshape(-1, 3), albedo.reshape(-1, 3).astype(np.float32),
                              np.zeros(k * q, np.int32), emission.reshape(-1)))  # fmt: skip
    return QuadSoup.concat(parts)


@dataclass
class RoomView:
    """The room seen by one camera: radiance ``[H, W, 3]`` float32 and where the floor shows."""

    radiance: np.ndarray
    floor: np.ndarray  # [H, W] bool: the pixel sees the floor


def _lit_texture(name: str, tex: np.ndarray, room: Room, lights: Lights, step: int = 12) -> np.ndarray:
    """The texture with the scene's light baked in, halved to fit uint8 (``value = albedo * light / 2``)."""
    h, w = tex.shape[:2]
    gv, gu = np.mgrid[0 : h + step : step, 0 : w + step : step].astype(np.float64)
    scale = room.ppm if name == "floor" else room.wall_ppm
    a, b = gu.ravel() / scale, gv.ravel() / scale
    lo, hi = room.lo, room.hi
    n = len(a)
    if name in ("floor", "ceiling"):
        pts = np.stack([lo[0] + a, lo[1] + b, np.full(n, 0.0 if name == "floor" else hi[2])], 1)
        normal = [0.0, 0.0, 1.0 if name == "floor" else -1.0]
    elif name in ("wall_x0", "wall_x1"):
        pts = np.stack([np.full(n, lo[0] if name == "wall_x0" else hi[0]), lo[1] + a, hi[2] - b], 1)
        normal = [1.0 if name == "wall_x0" else -1.0, 0.0, 0.0]
    else:
        pts = np.stack([lo[0] + a, np.full(n, lo[1] if name == "wall_y0" else hi[1]), hi[2] - b], 1)
        normal = [0.0, 1.0 if name == "wall_y0" else -1.0, 0.0]
    light = shade(pts, np.tile(np.array(normal), (n, 1)), lights)
    if name == "ceiling":
        light = light + lights.ambient * 0.8  # light bounced off the floor
    small = np.clip(light.reshape(gv.shape[0], gv.shape[1], 3) * 127.5, 0, 255).astype(np.uint8)
    light_u8 = cv2.resize(small, (gv.shape[1] * step, gv.shape[0] * step), interpolation=cv2.INTER_LINEAR)[
        :h, :w
    ]
    return cv2.multiply(tex, light_u8, scale=1 / 255.0)


def render_room(room: Room, cam: FisheyeCamera, lights: Lights) -> RoomView:
    """Paint floor, walls and ceiling into the camera's image (rays -> plane hits -> texture remap)."""
    dx, dy, dz, inside = cam.pixel_ray_components()
    c = cam.position.astype(np.float32)
    eps = np.float32(1e-6)

    def axis_t(d: np.ndarray, k: int) -> np.ndarray:
        # distance along the ray to the plane the ray heads towards on axis k
        target = np.where(d < 0, np.float32(room.lo[k] - c[k]), np.float32(room.hi[k] - c[k]))
        return target / np.where(np.abs(d) < eps, eps, d)

    tz, tx_, ty = axis_t(dz, 2), axis_t(dx, 0), axis_t(dy, 1)
    t = np.minimum(np.minimum(tz, tx_), ty)
    px, py, pz = c[0] + dx * t, c[1] + dy * t, c[2] + dz * t
    on_z, on_x = tz == t, (tx_ == t) & (tz != t)
    # surface index: 0 floor, 1 ceiling, 2 wall_x0, 3 wall_x1, 4 wall_y0, 5 wall_y1
    surf = np.where(on_z, (dz >= 0).view(np.uint8), np.where(on_x, 2 + (dx >= 0), 4 + (dy >= 0))).astype(
        np.uint8
    )
    names = ["floor", "ceiling", *WALLS]
    texs = [_lit_texture(n, room.textures[n], room, lights) for n in names]
    aw = max(x.shape[1] for x in texs)
    offsets = np.cumsum([0] + [x.shape[0] + 2 for x in texs])
    atlas = np.zeros((int(offsets[-1]), aw, 3), np.uint8)
    for tex, off in zip(texs, offsets[:-1], strict=True):
        atlas[off : off + tex.shape[0], : tex.shape[1]] = tex
    lo0, lo1, hi2 = (np.float32(v) for v in (room.lo[0], room.lo[1], room.hi[2]))
    rx, ry, top = px - lo0, py - lo1, hi2 - pz
    scale = np.where(surf == 0, np.float32(room.ppm), np.float32(room.wall_ppm))
    u = np.where(surf <= 1, rx, np.where(surf <= 3, ry, rx)) * scale
    v = np.where(surf <= 1, ry, top) * scale
    tex_w = np.array([x.shape[1] for x in texs], np.float32)[surf]
    tex_h = np.array([x.shape[0] for x in texs], np.float32)[surf]
    u = np.minimum(np.maximum(u, np.float32(0.5)), tex_w - np.float32(1.5))
    v = (
        np.minimum(np.maximum(v, np.float32(0.5)), tex_h - np.float32(1.5))
        + offsets[:-1].astype(np.float32)[surf]
    )
    img = cv2.remap(
        atlas, u.astype(np.float32, copy=False), v.astype(np.float32, copy=False), cv2.INTER_LINEAR
    )
    radiance = np.multiply(img, np.float32(2.0 / 255.0), dtype=np.float32)
    return RoomView(radiance=radiance, floor=(surf == 0) & inside)
