"""Shared fixtures of the synthetic-renderer tests: small renders, made once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from models.synth.dataset import render_dataset


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four independent 256 px scenes written as JPEGs + annotations.json."""
    out = tmp_path_factory.mktemp("synth_ds")
    return render_dataset(out, frames=4, size=256, seed=3, people=(2, 6), progress=False)


@pytest.fixture(scope="session")
def small_video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 256 px, 12-frame sequence as H.264 MP4 with its JSON beside it."""
    out = tmp_path_factory.mktemp("synth_video")
    return render_dataset(
        None, frames=12, size=256, seed=4, people=(2, 5), fps=8.0, video=out / "clip.mp4", progress=False
    )
