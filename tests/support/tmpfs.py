"""The ``small_disk`` fixture (a 512 KiB tmpfs; root only, else the test skips), ``fill``, and
``daemon_config`` for a daemon whose data dir is on it."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import daemon_media as dm
import pytest

from service.config.model import CameraConfig, DaemonConfig


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 512 KiB tmpfs (root only)."""
    path = tmp_path / "small"
    path.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    result = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(path)], capture_output=True
    )
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    yield path
    subprocess.run(["umount", "-l", str(path)], check=False)


def fill(path: Path) -> Path:
    """Write a file until the disk is full; returns it."""
    filler = path / "filler"
    with open(filler, "ab", buffering=0) as fh:
        try:
            while True:
                fh.write(b"\0" * 1024)
        except OSError:
            pass
    return filler


def daemon_config(tmp_path: Path, data_dir: Path, flush_interval_s: float) -> DaemonConfig:
    """One looped clip (``cam0``) with the constant detector, history in ``data_dir``, no Zenoh,
    HTTP on a free port."""
    clip = dm.make_clip(tmp_path / "clip.mp4", frames=15)
    config = DaemonConfig(cameras=[CameraConfig(id="cam0", source=str(clip), loop=True)], data_dir=data_dir)
    config.model.weights = dm.make_constant_weights(tmp_path / "constant.pt")
    config.model.detector = "sarm"  # the auto lifecycle has tests of its own
    config.store.flush_interval_s = flush_interval_s
    config.zenoh.enabled = False
    config.http.port = 0
    return config
