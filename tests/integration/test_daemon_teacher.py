"""The daemon with ``model.detector: teacher``: counts from the COCO teacher, video at the camera's rate."""

from __future__ import annotations

import sys
from fractions import Fraction
from pathlib import Path

import av
import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "models" / "teacher"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

from polling import wait_until
from teacher_support import person_in_fisheye

from service.app import Daemon, load_configured_detector
from service.config.model import CameraConfig, DaemonConfig, ModelConfig


def _clip(path: Path, frames: int = 20, fps: int = 10) -> Path:
    image = person_in_fisheye(120.0, size=512)[0]
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=Fraction(fps))
        stream.width, stream.height, stream.pix_fmt = 512, 512, "yuv420p"
        stream.options = {"preset": "ultrafast", "g": "10", "bf": "0"}
        for _ in range(frames):
            out.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="bgr24")))
        out.mux(stream.encode())
    return path


def test_config_switch_builds_the_teacher() -> None:
    from models.teacher import FisheyeTeacher

    config = DaemonConfig(model=ModelConfig(detector="teacher", conf_threshold=0.5, threads=1))
    detector = load_configured_detector(config)
    assert isinstance(detector, FisheyeTeacher) and detector.conf_threshold == 0.5
    with pytest.raises(ValueError, match="SARM"):
        ModelConfig(detector="teacher", weights=Path("x.pt"))


def test_daemon_counts_with_the_teacher_while_video_keeps_the_camera_rate(tmp_path: Path) -> None:
    config = DaemonConfig(
        cameras=[CameraConfig(id="cam0", source=str(_clip(tmp_path / "clip.mp4")), loop=True)],
        data_dir=tmp_path / "data",
        model=ModelConfig(detector="teacher", threads=1),
    )
    config.zenoh.enabled = False
    config.http.port = 0
    with Daemon(config) as daemon:
        cam = daemon.hub.get("cam0")
        assert cam is not None
        assert wait_until(lambda: cam.counters.detections_run >= 3, 120), "the teacher produced no counts"
        assert cam.counters.frames_encoded > cam.counters.detections_run  # video is not held to the detector
        body = httpx.get(f"http://127.0.0.1:{daemon.http_port}/api/v1/cameras/cam0/count", timeout=5).json()
        assert body["count"] == 1
        dets = httpx.get(
            f"http://127.0.0.1:{daemon.http_port}/api/v1/cameras/cam0/detections", timeout=5
        ).json()
        assert len(dets["detections"]) == 1
