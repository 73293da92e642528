"""Fixtures for the training tests: tiny datasets of drawn rotated "people" in a fisheye disc."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest


def box_polygon(box: np.ndarray) -> np.ndarray:
    """``[4, 2]`` corners of ``[cx, cy, w, h, deg clockwise]`` (y down), float32."""
    cx, cy, w, h, a = (float(v) for v in box)
    c, s = math.cos(math.radians(a)), math.sin(math.radians(a))
    pts = [(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)]
    return np.array([(cx + x * c - y * s, cy + x * s + y * c) for x, y in pts], dtype=np.float32)


def draw_frame(rng: np.random.Generator, size: int, people: int) -> tuple[np.ndarray, np.ndarray]:
    """A dark fisheye disc with ``people`` bright radial rotated rectangles; ``(BGR image, [N, 5])``."""
    image = np.zeros((size, size, 3), np.uint8)
    cv2.circle(image, (size // 2, size // 2), size // 2 - 1, (60, 60, 60), -1)
    boxes = []
    for _ in range(people):
        r = rng.uniform(0.1, 0.38) * size
        phi = rng.uniform(0, 2 * math.pi)
        cx, cy = size / 2 + r * math.cos(phi), size / 2 + r * math.sin(phi)
        w, h = rng.uniform(0.07, 0.1) * size, rng.uniform(0.14, 0.2) * size
        angle = math.degrees(math.atan2(-(cx - size / 2), cy - size / 2))
        angle = (angle + 90) % 180 - 90
        box = np.array([cx, cy, w, h, angle], np.float32)
        colour = tuple(int(c) for c in rng.integers(150, 255, size=3))
        cv2.fillPoly(image, [np.round(box_polygon(box)).astype(np.int32)], colour)
        cv2.circle(image, (round(cx), round(cy)), round(w / 3), (30, 30, 30), -1)  # a "head"
        boxes.append(box)
    return image, np.array(boxes, np.float32).reshape(-1, 5)


def write_drawn_dataset(folder: Path, frames: int, size: int, seed: int) -> Path:
    """Write ``frames`` drawn frames as JPEGs + a CEPDOF-style ``annotations.json``; returns the JSON."""
    rng = np.random.default_rng(seed)
    (folder / "images").mkdir(parents=True, exist_ok=True)
    images, anns = [], []
    for i in range(frames):
        image, boxes = draw_frame(rng, size, int(rng.integers(1, 4)))
        name = f"images/f{i:04d}.png"
        cv2.imwrite(str(folder / name), image)
        images.append({"id": f"f{i:04d}", "file_name": name, "width": size, "height": size})
        for box in boxes:
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": f"f{i:04d}",
                    "bbox": [float(v) for v in box],
                    "category_id": 1,
                    "iscrowd": 0,
                }
            )
    path = folder / "annotations.json"
    path.write_text(
        json.dumps({"images": images, "annotations": anns, "categories": [{"id": 1, "name": "person"}]})
    )
    return path


@pytest.fixture(scope="session")
def drawn_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """8 drawn 128x128 frames (1-3 people each)."""
    return write_drawn_dataset(tmp_path_factory.mktemp("drawn"), frames=8, size=128, seed=0)
