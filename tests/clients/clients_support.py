"""Fixtures for the clients' tests: a real daemon (``service.app.Daemon``) on a rendered clip whose
scene changes, with a real detector whose count follows the scene, and a headless Chromium.

The clip (H.264, PyAV) alternates every second between an empty dark frame and the moving-blob
scene of ``tests/support/daemon_media.py``; the detector is ``sarm-tiny`` with its objectness
restricted to the coarsest level and scaled up, so its count after ONMS depends on the image
(about 24 on the dark frame, 16-18 on the blobs): "the count changes when the scene changes".
"""

from __future__ import annotations

import argparse
import io
import sys
from collections.abc import Iterator
from contextlib import redirect_stderr, redirect_stdout
from fractions import Fraction
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "support"))

import daemon_media as dm  # noqa: E402
from chromium import launch_chromium  # noqa: E402
from polling import wait_until  # noqa: E402

WEB_ROOT = REPO / "clients" / "web"
ARTIFACTS = REPO / "test-artifacts"
PHONE = {
    "viewport": {"width": 390, "height": 844},
    "is_mobile": True,
    "has_touch": True,
    "device_scale_factor": 2,
}
WALL = {"viewport": {"width": 1920, "height": 1080}, "device_scale_factor": 1}
TABLET = {
    "viewport": {"width": 820, "height": 1180},
    "is_mobile": True,
    "has_touch": True,
    "device_scale_factor": 1,
}


def run_watch(argv: list[str]) -> tuple[int, str, str]:
    """``occupancy watch ARGV`` in this process: (exit code, stdout, stderr)."""
    from clients import watch

    parser = argparse.ArgumentParser()
    watch.add_arguments(parser)
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = watch.run(parser.parse_args(argv))
    return code, out.getvalue(), err.getvalue()


def make_scene_weights(path: Path) -> Path:
    import torch

    from models.net import build_model
    from models.weights import WeightsMeta, save_weights

    torch.manual_seed(0)
    model = build_model("sarm-tiny", input_size=128)
    with torch.no_grad():
        heads: Any = model.heads
        for level, head in enumerate(heads):
            weight = head.conv.weight.view(head.n_anchors, 6, -1)
            bias = head.conv.bias.view(head.n_anchors, 6)
            if level == 2:
                weight[:, 5] *= 1000.0
                bias[:, 5] = 0.0
            else:
                weight[:, 5] = 0.0
                bias[:, 5] = -20.0
    save_weights(path, model, WeightsMeta.for_model(model, conf_threshold=0.5))
    return path


def make_scene_clip(path: Path, *, size: int = 320, fps: int = 15, seconds: int = 2) -> Path:
    """Dark frames for the first second, the moving blobs for the next (H.264 MP4, GOP 15)."""
    import av
    import numpy as np

    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=Fraction(fps))
        stream.width = stream.height = size
        stream.pix_fmt = "yuv420p"
        stream.options = {"preset": "ultrafast", "g": str(fps), "bf": "0"}
        for i in range(fps * seconds):
            if (i // fps) % 2 == 0:
                image = np.zeros((size, size, 3), dtype=np.uint8)
            else:
                image = dm.moving_frame(i, size, size)
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="bgr24")):
                out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)
    return path


@pytest.fixture(scope="session")
def scene_weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_scene_weights(tmp_path_factory.mktemp("weights") / "scene.pt")


@pytest.fixture(scope="session")
def scene_clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_scene_clip(tmp_path_factory.mktemp("clips") / "scene.mp4")


class Daemons:
    """Start real daemons on the scene clip; every one still running is stopped at teardown."""

    def __init__(self, weights: Path, clip: Path, data_dir: Path) -> None:
        self.weights, self.clip, self.data_dir = weights, clip, data_dir
        self.running: list[Any] = []

    def start(
        self,
        *,
        port: int = 0,
        token: str | None = None,
        cameras: tuple[str, ...] = ("cam0",),
        zenoh_connect: list[str] | None = None,
        detect_hz: float | None = 6.0,
        analytics: dict[str, dict[str, Any]] | None = None,
        detector: str = "sarm",
    ) -> Any:
        """``analytics`` maps a camera id to extra camera settings (its ``zones`` and ``lines``);
        ``detector`` is ``model.detector`` (``sarm``: the auto lifecycle has tests of its own)."""
        from service.app import Daemon
        from service.config.model import CameraConfig, DaemonConfig

        extra = analytics or {}
        config = DaemonConfig(
            cameras=[
                CameraConfig.model_validate(
                    {"id": c, "source": str(self.clip), "loop": True, **extra.get(c, {})}
                )
                for c in cameras
            ],
            data_dir=self.data_dir,
        )
        config.model.weights = self.weights
        config.model.detector = detector  # type: ignore[assignment]
        config.model.detect_hz = detect_hz
        config.model.smoothing_window = 3
        config.video.gop = 15
        config.store.flush_interval_s = 0.2
        config.http.port = port
        config.http.token = token
        config.http.shutdown_timeout_s = 1.0
        if zenoh_connect:
            config.zenoh.mode = "client"
            config.zenoh.connect = zenoh_connect
        else:
            config.zenoh.enabled = False
        daemon = Daemon(config)
        daemon.start()
        self.running.append(daemon)
        return daemon

    def stop(self, daemon: Any) -> None:
        daemon.stop()
        if daemon in self.running:
            self.running.remove(daemon)

    def close(self) -> None:
        for daemon in reversed(self.running):
            daemon.stop()
        self.running.clear()


@pytest.fixture
def daemons(scene_weights: Path, scene_clip: Path, tmp_path: Path) -> Iterator[Daemons]:
    runner = Daemons(scene_weights, scene_clip, tmp_path / "data")
    yield runner
    runner.close()


@pytest.fixture(scope="module")
def module_daemon(
    scene_weights: Path, scene_clip: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Any]:
    """One daemon (no token, cameras cam0 and lobby) shared by a module's tests."""
    runner = Daemons(scene_weights, scene_clip, tmp_path_factory.mktemp("data"))
    daemon = runner.start(cameras=("cam0", "lobby"))
    cam = daemon.hub.get("cam0")
    wait_until(lambda: cam.counts.latest is not None and cam.video_format is not None, 30)
    yield daemon
    runner.close()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    yield from launch_chromium()


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS
