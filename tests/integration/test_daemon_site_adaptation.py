"""Background site adaptation in a running daemon: frames collected from the camera, a real
``occupancy adapt`` child process, the camera switched to the adapted weights while it streams, the
state served over HTTP, and a restart that runs the adapted weights again without adapting again."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "models" / "teacher"))

import daemon_media as dm
from polling import wait_until
from teacher_support import person_in_fisheye

from models.weights import load_weights
from service.app import Daemon
from service.config.model import AdaptationConfig, CameraConfig, DaemonConfig
from service.types import AdaptationState

pytestmark = pytest.mark.timeout(420)


def _camera_folder(folder: Path) -> Path:
    """A 'camera': the test person walking round the fisheye disc, one frame every 30 degrees."""
    folder.mkdir(parents=True)
    for i, theta in enumerate(range(0, 360, 30)):
        cv2.imwrite(str(folder / f"frame_{i:03d}.png"), person_in_fisheye(float(theta), size=384)[0])
    return folder


def _config(tmp_path: Path, init: Path, **adaptation: object) -> DaemonConfig:
    camera = CameraConfig(
        id="cam0",
        source=str(tmp_path / "camera"),
        loop=True,
        fps=10,
        adaptation=AdaptationConfig(enabled=True, frames=5, interval_s=0, minutes=0.05, **adaptation),
    )
    config = DaemonConfig(cameras=[camera], data_dir=tmp_path / "data")
    config.model.weights = init
    config.model.detector = "sarm"  # the auto lifecycle has tests of its own
    config.zenoh.enabled = False
    config.http.port = 0
    return config


def test_daemon_adapts_a_camera_in_the_background_and_keeps_it_after_a_restart(tmp_path: Path) -> None:
    _camera_folder(tmp_path / "camera")
    init = dm.make_tiny_weights(tmp_path / "tiny.pt")
    init_sha = load_weights(init)[1].sha256
    config = _config(tmp_path, init, min_gain=-1.0)  # whatever the tiny network learns is taken
    site = tmp_path / "data" / "adaptation" / "cam0" / "site.pt"

    with Daemon(config) as daemon:
        cam = daemon.hub.get("cam0")
        assert cam is not None and daemon.pipeline is not None
        base = f"http://127.0.0.1:{daemon.http_port}/api/v1/cameras"
        first = httpx.get(f"{base}/cam0/adaptation", timeout=5).json()
        assert first["state"] in {"collecting", "adapting"} and first["frames_needed"] == 5
        assert daemon.pipeline.detect.detectors["cam0"].meta.sha256 == init_sha

        assert wait_until(lambda: cam.adaptation is not None and cam.adaptation.state not in
                          {AdaptationState.COLLECTING, AdaptationState.ADAPTING}, 360, 0.5)  # fmt: skip
        status = cam.adaptation
        assert status is not None and status.state == AdaptationState.ADAPTED, status
        assert status.frames == 5 and status.runs == 1 and status.weights == str(site)

        _, meta = load_weights(site)  # a valid weights file, adapted from the camera's weights
        record = meta.recipe["adapt"]
        assert record["init_sha256"] == init_sha and record["frames"] == 5
        assert daemon.pipeline.detect.detectors["cam0"].meta.sha256 == meta.sha256  # swapped in
        encoded, runs = cam.counters.frames_encoded, cam.counters.detections_run
        assert wait_until(lambda: cam.counters.detections_run > runs + 2, 30)  # counts go on
        assert wait_until(lambda: cam.counters.frames_encoded > encoded + 2, 30)  # and the video

        doc = httpx.get(f"{base}/cam0/adaptation", timeout=5).json()
        assert doc["state"] == "adapted" and doc["weights"] == str(site) and doc["camera"] == "cam0"
        assert set(doc["after"]) >= {"ap50", "ap", "count_mae", "conf"} and doc["before"] is not None
        assert (tmp_path / "data" / "adaptation" / "cam0" / "adapt.log").is_file()
        metrics = httpx.get(f"http://127.0.0.1:{daemon.http_port}/metrics", timeout=5).text
        assert 'occupancy_adaptation_state{camera="cam0",state="adapted"} 1.0' in metrics
        assert 'occupancy_adaptation_state{camera="cam0",state="collecting"} 0.0' in metrics
        assert (
            f'occupancy_adaptation_ap50{{camera="cam0",weights="after"}} {float(doc["after"]["ap50"])}'
            in metrics
        )

    with Daemon(config) as daemon:  # a restart: the adapted weights run from the start, no new run
        cam = daemon.hub.get("cam0")
        assert cam is not None and daemon.pipeline is not None
        assert cam.adaptation is not None and cam.adaptation.state == AdaptationState.ADAPTED
        assert cam.adaptation.runs == 1 and cam.adaptation.after == status.after
        assert daemon.pipeline.detect.detectors["cam0"].meta.sha256 == meta.sha256
        runs = cam.counters.detections_run
        assert wait_until(lambda: cam.counters.detections_run > runs + 2, 30)
        assert cam.adaptation.runs == 1


def test_a_camera_without_adaptation_answers_404_with_a_reason(tmp_path: Path) -> None:
    clip = dm.make_clip(tmp_path / "clip.mp4", frames=10)
    config = DaemonConfig(
        cameras=[CameraConfig(id="cam0", source=str(clip), loop=True)], data_dir=tmp_path / "d"
    )
    config.model.weights = dm.make_tiny_weights(tmp_path / "tiny.pt")
    config.model.detector = "sarm"  # the auto lifecycle has tests of its own
    config.zenoh.enabled = False
    config.http.port = 0
    with Daemon(config) as daemon:
        reply = httpx.get(f"http://127.0.0.1:{daemon.http_port}/api/v1/cameras/cam0/adaptation", timeout=5)
        assert reply.status_code == 404 and reply.json()["error"] == "adaptation_off"
        assert not (tmp_path / "d" / "adaptation").exists()
