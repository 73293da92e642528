"""Same seed, same frames; another seed, other frames."""

from __future__ import annotations

import numpy as np

from models.synth.scene import SceneConfig, SceneRenderer


def test_same_seed_same_frames_whatever_the_order() -> None:
    cfg = SceneConfig(size=192, people=(2, 6))
    a = SceneRenderer(cfg, seed=7)
    first = [a.render() for _ in range(2)]
    b = SceneRenderer(cfg, seed=7)
    second_frame = b.render_frame(1)
    np.testing.assert_array_equal(first[1][0], second_frame.image)
    np.testing.assert_array_equal(first[1][1], second_frame.boxes)
    np.testing.assert_array_equal(first[1][2], second_frame.person_ids)
    other = SceneRenderer(cfg, seed=8).render_frame(1)
    assert not np.array_equal(other.image, second_frame.image)


def test_sequences_repeat_for_a_seed() -> None:
    cfg = SceneConfig(size=160, people=(2, 4))
    one = [f.image for f in SceneRenderer(cfg, seed=2).sequence(5, fps=10)]
    two = [f.image for f in SceneRenderer(cfg, seed=2).sequence(5, fps=10)]
    for x, y in zip(one, two, strict=True):
        np.testing.assert_array_equal(x, y)
