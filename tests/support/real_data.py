"""Where the tests find the real fisheye frames, and how a test that needs them skips without them.

The frames live outside the repository, in ``../shared/data/real`` beside the checkout; a user's
fresh clone has no ``../shared``, so a test that needs them skips there with the reason. The
environment variable ``OCCUPANCY_REAL_DATA`` names another folder; pointing it at a folder that does
not exist hides the frames, which is how CI checks that the suite passes without them.

Under CI (``CI`` set) with the default location, missing frames fail the test instead: CI has
``../shared``, so there a missing file is a broken checkout, not a user's clone.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ENV = "OCCUPANCY_REAL_DATA"
"""The environment variable that overrides the real frames' folder."""

DEFAULT_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"
"""``../shared/data/real`` next to the repository."""

FIRST_FRAME = "ytb_000001"
"""The labelled real frame (``.jpg`` and its CEPDOF-style ``.json``)."""


def real_data_dir() -> Path:
    """The real frames' folder: ``$OCCUPANCY_REAL_DATA`` if set, else ``../shared/data/real``."""
    override = os.environ.get(ENV)
    return Path(override) if override else DEFAULT_DIR


def _missing_reason(path: Path) -> str:
    return f"the real frames are missing ({path}: a user's clone has no ../shared; ${ENV} names the folder)"


def real_file(name: str) -> Path:
    """``real_data_dir() / name``; skips the calling test when it is absent (fails under CI, unless
    ``$OCCUPANCY_REAL_DATA`` deliberately points elsewhere)."""
    path = real_data_dir() / name
    if not path.is_file():
        if os.environ.get("CI") and not os.environ.get(ENV):
            pytest.fail(f"the real data is missing under CI: {path}")
        pytest.skip(_missing_reason(path))
    return path


@pytest.fixture
def real_dir() -> Path:
    """The real frames' folder, holding at least the labelled frame (else the test skips)."""
    real_file(f"{FIRST_FRAME}.jpg")
    real_file(f"{FIRST_FRAME}.json")
    return real_data_dir()


@pytest.fixture
def real_gt_path() -> Path:
    """The labelled real frame's CEPDOF-style annotation file (else the test skips)."""
    return real_file(f"{FIRST_FRAME}.json")
