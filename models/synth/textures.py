"""Procedural textures (BGR uint8) for floors, walls and ceilings, at ``ppm`` pixels per metre."""

from __future__ import annotations

import cv2
import numpy as np

FLOOR_KINDS = ("carpet", "tiles", "wood", "concrete", "linoleum")

FLOOR_BASES = {
    "carpet": [[0.42, 0.42, 0.42], [0.45, 0.35, 0.28], [0.30, 0.32, 0.35], [0.32, 0.40, 0.45], [0.28, 0.38, 0.30],
               [0.55, 0.55, 0.55], [0.25, 0.22, 0.35]],
    "tiles": [[0.80, 0.80, 0.80], [0.70, 0.74, 0.76], [0.55, 0.60, 0.64], [0.85, 0.85, 0.82], [0.40, 0.42, 0.45]],
    "wood": [[0.30, 0.45, 0.62], [0.22, 0.35, 0.50], [0.40, 0.55, 0.70], [0.18, 0.25, 0.35]],
    "concrete": [[0.70, 0.70, 0.70], [0.62, 0.64, 0.66], [0.78, 0.77, 0.75], [0.55, 0.55, 0.55]],
    "linoleum": [[0.62, 0.68, 0.70], [0.55, 0.62, 0.55], [0.70, 0.70, 0.62], [0.50, 0.50, 0.52]],
}  # fmt: skip
WALL_PAINTS = np.array(
    [[0.90, 0.90, 0.90], [0.82, 0.86, 0.88], [0.78, 0.82, 0.84], [0.70, 0.78, 0.82], [0.86, 0.84, 0.80],
     [0.72, 0.72, 0.72], [0.80, 0.86, 0.80], [0.88, 0.90, 0.94], [0.55, 0.65, 0.72]]
)  # fmt: skip


def noise(rng: np.random.Generator, h: int, w: int, cell: float, octaves: int = 3) -> np.ndarray:
    """Smooth value noise ``[h, w]`` float32 with zero mean, unit-ish amplitude; ``cell`` in pixels is
    the size of the coarsest features (octaves are summed at a reduced resolution, then upsampled)."""
    finest = cell / 2 ** (octaves - 1)
    down = max(1.0, finest / 2)
    lh, lw = max(2, int(h / down)), max(2, int(w / down))
    out = np.zeros((lh, lw), np.float32)
    amp, total, c = 1.0, 0.0, cell / down
    for _ in range(octaves):
        gh, gw = max(2, int(lh / c) + 2), max(2, int(lw / c) + 2)
        grid = rng.standard_normal((gh, gw), dtype=np.float32)
        out += amp * cv2.resize(grid, (lw, lh), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= 0.5
        c = max(1.0, c / 2)
    out /= total
    return out if (lh, lw) == (h, w) else cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)


_GRAIN_TILE = np.random.default_rng(12345).standard_normal((256, 256), dtype=np.float32)


def grain(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Per-pixel white noise ``[h, w]`` float32 (unit variance) cut from a fixed tile at a random offset."""
    reps = (h // 256 + 2, w // 256 + 2)
    oy, ox = int(rng.integers(256)), int(rng.integers(256))
    k = int(rng.integers(4))
    return np.tile(np.rot90(_GRAIN_TILE, k), reps)[oy : oy + h, ox : ox + w]


def _to_u8(img: np.ndarray) -> np.ndarray:
    return cv2.convertScaleAbs(img, alpha=255.0)


def floor_texture(
    rng: np.random.Generator, kind: str, width_m: float, depth_m: float, ppm: float
) -> np.ndarray:
    """A floor ``[depth_m * ppm, width_m * ppm, 3]`` of the given kind (one of ``FLOOR_KINDS``)."""
    w, h = max(8, int(width_m * ppm)), max(8, int(depth_m * ppm))
    bases = FLOOR_BASES[kind]
    tint = rng.uniform(0.95, 1.05, 3) * rng.uniform(0.85, 1.12)  # brightness varies more than hue
    base = np.array(bases[rng.integers(len(bases))], np.float32) * tint.astype(np.float32)
    img = np.ones((h, w, 3), np.float32) * base
    if kind == "carpet":
        fine = grain(rng, h, w) * 0.06
        img *= (1 + fine + 0.06 * noise(rng, h, w, ppm * 0.8))[..., None]
        if rng.random() < 0.5:  # carpet tiles laid in alternating directions
            t = max(2, int(0.5 * ppm))
            yy, xx = np.mgrid[0:h, 0:w]
            img *= (1 + 0.025 * (((yy // t) + (xx // t)) % 2 * 2 - 1))[..., None].astype(np.float32)
    elif kind == "tiles":
        t = max(4, int(rng.uniform(0.3, 0.6) * ppm))
        ny, nx = h // t + 1, w // t + 1
        per_tile = 1 + 0.05 * rng.standard_normal((ny, nx)).astype(np.float32)
        img *= cv2.resize(per_tile, (nx * t, ny * t), interpolation=cv2.INTER_NEAREST)[:h, :w, None]
        img *= (1 + 0.04 * noise(rng, h, w, ppm))[..., None]
        grout = np.array(bases[rng.integers(len(bases))], np.float32) * rng.uniform(0.5, 0.8)
        gw = max(1, int(0.008 * ppm))
        for y0 in range(0, h, t):
            img[y0 : y0 + gw] = grout
        for x0 in range(0, w, t):
            img[:, x0 : x0 + gw] = grout
    elif kind == "wood":
        pw = max(3, int(rng.uniform(0.1, 0.2) * ppm))
        streaks = noise(rng, h, max(2, w // 8), ppm * 0.05, 2)
        streaks = cv2.resize(streaks, (w, h), interpolation=cv2.INTER_LINEAR)
        img *= (1 + 0.10 * streaks)[..., None]
        for y0 in range(0, h, pw):
            img[y0 : y0 + pw] *= rng.uniform(0.82, 1.15)
            img[y0 : y0 + 1] *= 0.7
            x = int(rng.uniform(0, 1.5) * ppm)
            while x < w:
                img[y0 : y0 + pw, x : x + 1] *= 0.75
                x += int(rng.uniform(0.8, 2.0) * ppm)
    else:  # concrete / linoleum
        img *= (1 + 0.07 * noise(rng, h, w, ppm * 1.5, 4))[..., None]
        specks = grain(rng, h, w) > 2.33
        img[specks] *= 0.8
    return _to_u8(img)


def wall_texture(
    rng: np.random.Generator, length_m: float, height_m: float, ppm: float, paint: np.ndarray
) -> np.ndarray:
    """A painted wall ``[height * ppm, length * ppm, 3]`` with a baseboard (features drawn later)."""
    w, h = max(8, int(length_m * ppm)), max(8, int(height_m * ppm))
    img = np.ones((h, w, 3), np.float32) * paint.astype(np.float32)
    img *= (1 + 0.025 * noise(rng, h, w, ppm * 2, 2))[..., None]
    bb = max(1, int(0.08 * ppm))
    img[h - bb :] = paint * rng.uniform(0.35, 0.8)
    return _to_u8(img)


def ceiling_texture(rng: np.random.Generator, width_m: float, depth_m: float, ppm: float) -> np.ndarray:
    """Suspended-ceiling tiles ``[depth * ppm, width * ppm, 3]``."""
    w, h = max(8, int(width_m * ppm)), max(8, int(depth_m * ppm))
    img = np.ones((h, w, 3), np.float32) * rng.uniform(0.8, 0.95)
    t = max(3, int(0.6 * ppm))
    img[::t] *= 0.7
    img[:, ::t] *= 0.7
    return _to_u8(img)


def draw_person_picture(
    img: np.ndarray, x0: int, y0: int, x1: int, y1: int, rng: np.random.Generator
) -> None:
    """Paint a front-view picture of 1-4 people into ``img[y0:y1, x0:x1]`` (a poster or a projected
    slide: a distractor that must not be counted)."""
    w, h = x1 - x0, y1 - y0
    if w < 6 or h < 6:
        return
    bg = tuple(int(c) for c in rng.integers(60, 255, 3))
    cv2.rectangle(img, (x0, y0), (x1, y1), bg, -1)
    n = int(rng.integers(1, 5))
    for i in range(n):
        cx = x0 + int((i + 0.5) / n * w + rng.uniform(-0.1, 0.1) * w / n)
        ph = h * rng.uniform(0.55, 0.95)
        top = y1 - ph
        head_r = max(1, int(ph * 0.09))
        body_w = max(1, int(ph * 0.16))
        cloth = tuple(int(c) for c in rng.integers(10, 230, 3))
        skin = tuple(int(c) for c in (np.array([150, 175, 220]) * rng.uniform(0.3, 1.05)).clip(0, 255))
        hair = tuple(int(c) for c in rng.integers(5, 80, 3))
        cv2.rectangle(img, (cx - body_w, int(top + 2.2 * head_r)), (cx + body_w, y1), cloth, -1)
        cv2.ellipse(
            img, (cx, int(top + 2.4 * head_r)), (body_w + head_r // 2, head_r), 0, 180, 360, cloth, -1
        )
        cv2.circle(img, (cx, int(top + head_r)), head_r, skin, -1)
        cv2.ellipse(img, (cx, int(top + head_r * 0.8)), (head_r, int(head_r * 0.8)), 0, 180, 360, hair, -1)
