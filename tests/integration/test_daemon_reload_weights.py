"""New weights under a running daemon: picked up on change and on request, no restart, no video gap."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import daemon_media as dm
from polling import wait_until

import models
from service.app import Daemon
from service.config.model import CameraConfig, DaemonConfig


def _count_with(weights: Path) -> int:
    return len(models.load_detector(weights).detect(dm.moving_frame(0, 320, 320)))


def test_daemon_swaps_weights_while_streaming(tmp_path: Path) -> None:
    clip = dm.make_clip(tmp_path / "clip.mp4", frames=30)
    first = dm.make_constant_weights(tmp_path / "first.pt", level=2)
    second = dm.make_constant_weights(tmp_path / "second.pt", level=1)
    n_first, n_second = _count_with(first), _count_with(second)
    assert n_first != n_second
    live = tmp_path / "site.pt"
    shutil.copy(first, live)
    own = tmp_path / "lobby.pt"
    shutil.copy(second, own)
    config = DaemonConfig(
        cameras=[
            CameraConfig(id="cam0", source=str(clip), loop=True),
            CameraConfig(id="lobby", source=str(clip), loop=True, weights=own),
        ],
        data_dir=tmp_path / "data",
    )
    config.model.weights = live
    config.model.detector = "sarm"  # the auto lifecycle has tests of its own
    config.zenoh.enabled = False
    config.http.enabled = False
    with Daemon(config) as daemon:
        cam, lobby = daemon.hub.get("cam0"), daemon.hub.get("lobby")
        assert cam is not None and lobby is not None and daemon.weights_watcher is not None
        latest = lambda c: c.counts.latest.count if c.counts.latest else None  # noqa: E731
        assert wait_until(
            lambda: latest(cam) == n_first and latest(lobby) == n_second, 30
        )  # a camera's own weights

        encoded = cam.counters.frames_encoded
        tmp = tmp_path / ".site.pt.tmp"
        shutil.copy(second, tmp)
        os.replace(tmp, live)  # as `occupancy adapt` writes: atomically
        assert wait_until(lambda: latest(cam) == n_second, 30), "the new weights were not picked up"
        assert daemon.weights_watcher.reloads == 1
        assert cam.counters.frames_encoded > encoded  # video went on
        runs = cam.counters.detections_run
        assert wait_until(lambda: cam.counters.detections_run > runs + 2, 20)  # counts continue

        live.write_bytes(b"not a weights file")
        assert wait_until(lambda: daemon.weights_watcher.failures == 1, 30)
        runs = cam.counters.detections_run
        assert wait_until(lambda: cam.counters.detections_run > runs + 2, 20) and latest(cam) == n_second

        shutil.copy(first, own)
        os.utime(own, (1, 1))  # the change itself is not seen as one if the clock is coarse
        daemon.reload_weights()  # what SIGHUP does: every file now
        assert wait_until(lambda: latest(lobby) == n_first, 30)
        assert daemon.weights_watcher.reloads >= 2
        assert np.isfinite(cam.fps_in)
