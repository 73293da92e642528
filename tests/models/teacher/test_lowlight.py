"""The teacher's low-light input: dim frames smoothed and brightened, lit frames untouched; on real
frames made dark it finds more of the people (``models.teacher.lowlight``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from models.teacher.lowlight import MAX_GAIN, TARGET_P99, brighten_dim, low_light_gain


def room(rng: np.random.Generator) -> np.ndarray:
    """``[256, 256, 3]`` uint8: a lit room, a bright floor with a few brighter shapes in its top left."""
    image = np.full((256, 256, 3), 90, np.uint8)
    image[40:220, 40:220] = 170
    for _ in range(6):
        y, x = rng.integers(40, 100, 2)
        image[y : y + 20, x : x + 12] = 235
    return image


def test_a_lit_frame_is_left_alone_without_a_copy() -> None:
    lit = room(np.random.default_rng(0))
    assert low_light_gain(lit) < 1.5
    assert brighten_dim(lit) is lit


def test_a_dim_noisy_frame_is_brightened_to_the_target_and_smoothed() -> None:
    rng = np.random.default_rng(1)
    lit = room(rng).astype(np.float32)
    dim = np.clip(lit * 0.2 + rng.normal(0, 4, lit.shape), 0, 255).astype(np.uint8)
    out = brighten_dim(dim)
    assert out.shape == dim.shape and out.dtype == np.uint8
    assert abs(float(np.percentile(out, 99)) - TARGET_P99) < 25
    gain = low_light_gain(dim)
    floor = out[130:210, 130:210].astype(np.float32)  # plain floor: noise is all that varies there
    assert floor.std() < 4 * gain * 0.6  # smoothed: well under the noise the gain alone would give


def test_a_black_frame_gets_at_most_the_maximum_gain() -> None:
    black = np.random.default_rng(2).integers(0, 3, (128, 128, 3)).astype(np.uint8)
    assert low_light_gain(black) == MAX_GAIN
    assert int(brighten_dim(black).max()) <= 3 * MAX_GAIN


def test_on_real_frames_made_dark_the_teacher_finds_more_people_with_its_low_light_input(
    real_dir: Path,
) -> None:
    from models.teacher.measure import _teacher_row, measure, real_frames
    from models.teacher.teacher import TeacherConfig

    office = [f for f in real_frames(real_dir) if "office" in f.groups]
    assert office, f"{real_dir}: the office frames are missing from the real-frames folder"
    scores = {}
    for low_light in (False, True):
        _, detect, conf = _teacher_row("teacher", replace(TeacherConfig(), low_light=low_light))
        scores[low_light] = measure(detect, office, conf=conf, dark=True)["office"]
    assert scores[True]["ap50"] >= scores[False]["ap50"] + 0.08  # measured: 0.670 -> 0.824
    assert scores[True]["count_mae"] <= scores[False]["count_mae"]
