"""Pytest fixtures shared by the daemon's test folders (``from daemon_fixtures import *`` in a conftest)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import daemon_media as dm
import pytest
from polling import wait_until

from service.hub import CameraHub
from service.types import CameraInfo, CameraState, CameraStatus


@pytest.fixture(scope="session")
def tiny_weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real weights file: ``sarm-tiny`` with random weights (input 128)."""
    return dm.make_tiny_weights(tmp_path_factory.mktemp("weights") / "tiny.pt")


@pytest.fixture(scope="session")
def constant_weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real weights file whose detector finds the same 4x4 grid of boxes in every frame."""
    return dm.make_constant_weights(tmp_path_factory.mktemp("weights") / "constant.pt")


def load_detector(weights: Path):  # type: ignore[no-untyped-def]
    import models

    return models.load_detector(weights)


@pytest.fixture(scope="session")
def tiny_detector(tiny_weights: Path):  # type: ignore[no-untyped-def]
    return load_detector(tiny_weights)


@pytest.fixture(scope="session")
def constant_detector(constant_weights: Path):  # type: ignore[no-untyped-def]
    return load_detector(constant_weights)


@pytest.fixture(scope="session")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 s, 320x320, 15 fps H.264 MP4."""
    return dm.make_clip(tmp_path_factory.mktemp("clips") / "clip.mp4", frames=30)


class StateLog:
    """Every ``CameraStatus`` a camera publishes, with a way to wait for a state."""

    def __init__(self, cam: CameraHub) -> None:
        self.items: list[CameraStatus] = []
        self._cond = threading.Condition()
        cam.status.subscribe(self._add)

    def _add(self, status: CameraStatus) -> None:
        with self._cond:
            self.items.append(status)
            self._cond.notify_all()

    @property
    def states(self) -> list[CameraState]:
        return [s.state for s in self.items]

    def wait_for(self, state: CameraState, timeout: float, *, after: int = 0) -> CameraStatus | None:
        """The first status ``state`` at position ``>= after``, waiting up to ``timeout`` s."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for item in self.items[after:]:
                    if item.state is state:
                        return item
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)


@pytest.fixture
def make_cam() -> Callable[[str], tuple[CameraHub, StateLog]]:
    def make(camera_id: str = "cam0") -> tuple[CameraHub, StateLog]:
        cam = CameraHub(CameraInfo(camera_id, camera_id, "test"))
        return cam, StateLog(cam)

    return make


@pytest.fixture
def wait() -> Callable[..., bool]:
    return wait_until


__all__ = [
    "StateLog",
    "clip",
    "constant_detector",
    "constant_weights",
    "make_cam",
    "tiny_detector",
    "tiny_weights",
    "wait",
    "wait_until",
]
