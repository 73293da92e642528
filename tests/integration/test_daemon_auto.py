"""``model.detector: auto`` in a running daemon with the real teacher: a new camera is counted by the
teacher while it learns, proven when its adapted weights agree (SARM counts from then on, over HTTP and
``/metrics``), kept proven across a restart, sent back to the teacher when the audits disagree, and
counted with SARM (health degraded) when the teacher does not load or the adapted weights are corrupt.

The adaptation child is a real program that writes real weights: a SARM network whose heads ignore the
image (a 4x4 grid of boxes on every frame) and a summary with the agreement the test chooses, so the
phases change at once instead of after minutes of fine-tuning (the real ``occupancy adapt`` runs in
``test_daemon_site_adaptation.py`` and ``occupancy bench lifecycle``)."""

from __future__ import annotations

import json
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

from models.errors import WeightsError
from service.app import Daemon
from service.config.model import AdaptationConfig, AutoConfig, CameraConfig, DaemonConfig
from service.types import CountingPhase

pytestmark = pytest.mark.timeout(300)

ADAPT = """
import json, shutil, sys
shutil.copy(sys.argv[1], sys.argv[2])
after = {"ap50": AP50, "ap": 0.5, "count_mae": 0.1, "count_bias": 0.0, "conf": 0.5}
before = {"ap50": 0.1, "ap": 0.05, "count_mae": 3.0, "count_bias": 3.0, "conf": 0.5}
print(json.dumps({"weights": sys.argv[2], "before": before, "after": after, "holdout_frames": 4}))
"""


def adapt_with(grid: Path, ap50: float):  # type: ignore[no-untyped-def]
    def command(
        frames: Path, init: Path, out: Path, work: Path, cfg: AdaptationConfig, until: object = None
    ) -> list[str]:
        return [sys.executable, "-c", ADAPT.replace("AP50", str(ap50)), str(grid), str(out)]

    return command


@pytest.fixture(scope="module")
def media(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("auto")
    camera = root / "camera"
    camera.mkdir()
    for i, theta in enumerate(range(0, 360, 30)):  # the test person walking round the disc
        cv2.imwrite(str(camera / f"frame_{i:03d}.png"), person_in_fisheye(float(theta), size=384)[0])
    return {
        "camera": camera,
        "init": dm.make_tiny_weights(root / "tiny.pt"),
        "grid": dm.make_constant_weights(root / "grid.pt"),
    }


def config(media: dict[str, Path], data: Path, **auto: float) -> DaemonConfig:
    camera = CameraConfig(
        id="cam0", source=str(media["camera"]), loop=True, fps=10,
        adaptation=AdaptationConfig(frames=4, interval_s=0, min_change=0),
    )  # fmt: skip
    cfg = DaemonConfig(cameras=[camera], data_dir=data)
    assert cfg.model.detector == "auto" and cfg.adapts(camera)  # the defaults
    cfg.model.weights = media["init"]
    cfg.model.threads = 1
    # the synthetic frames are black around the person: the audits must not abstain for darkness
    cfg.model.auto = AutoConfig.model_validate({"min_brightness": 0, "max_noise": 255, **auto})
    cfg.zenoh.enabled = False
    cfg.http.port = 0
    return cfg


def counting_doc(daemon: Daemon) -> dict[str, object]:
    base = f"http://127.0.0.1:{daemon.http_port}/api/v1/cameras/cam0"
    camera = httpx.get(base, timeout=5).json()["counting"]
    count = httpx.get(f"{base}/count", timeout=5).json()["counting"]
    assert camera == count
    return dict(camera)


def metrics(daemon: Daemon) -> str:
    return httpx.get(f"http://127.0.0.1:{daemon.http_port}/metrics", timeout=5).text


def test_a_camera_learns_with_the_teacher_is_proven_and_stays_proven_after_a_restart(
    media: dict[str, Path], tmp_path: Path
) -> None:
    cfg = config(media, tmp_path / "data", audit_interval_s=3600)
    with Daemon(cfg, adapt_command=adapt_with(media["grid"], 0.95)) as daemon:
        cam = daemon.hub.get("cam0")
        assert cam is not None and daemon.pipeline is not None and daemon.pipeline.teacher is not None
        first = counting_doc(daemon)
        # learning counts with the teacher; a tiny camera may already be proven by the first request
        assert (first["phase"], first["detector"]) in {("learning", "teacher"), ("proven", "sarm")}, first
        assert wait_until(
            lambda: cam.counting.latest is not None and cam.counting.latest.phase is CountingPhase.PROVEN, 120
        )
        doc = counting_doc(daemon)
        assert doc["detector"] == "sarm" and doc["phase"] == "proven"
        assert doc["agreement"] == {"ap50": 0.95, "count_error": 0.1, "count_bias": 0.0, "frames": 4}
        assert wait_until(
            lambda: cam.counts.latest is not None and cam.counts.latest.count == 16, 30
        )  # SARM's grid
        text = metrics(daemon)
        assert 'occupancy_counting_detector{camera="cam0",detector="sarm"} 1.0' in text
        assert 'occupancy_counting_detector{camera="cam0",detector="teacher"} 0.0' in text
        assert 'occupancy_counting_agreement_ap50{camera="cam0"} 0.95' in text
        assert 'occupancy_counting_phase{camera="cam0",phase="proven"} 1.0' in text
        assert not any((tmp_path / "data" / "adaptation" / "cam0" / "frames").iterdir())  # deleted after
    state = json.loads((tmp_path / "data" / "adaptation" / "cam0" / "counting.json").read_text())
    assert state["phase"] == "proven" and state["history"][0]["phase"] == "learning"

    with Daemon(cfg, adapt_command=adapt_with(media["grid"], 0.95)) as daemon:  # a restart
        cam = daemon.hub.get("cam0")
        assert cam is not None and daemon.pipeline is not None
        assert counting_doc(daemon)["phase"] == "proven"
        runs = daemon.pipeline.detect.passes
        assert wait_until(
            lambda: daemon.pipeline is not None and daemon.pipeline.detect.passes > runs + 3, 30
        )
        assert wait_until(lambda: cam.counts.latest is not None and cam.counts.latest.count == 16, 30)


def test_audits_that_disagree_send_the_camera_back_to_the_teacher_to_learn_again(
    media: dict[str, Path], tmp_path: Path
) -> None:
    """SARM's grid of 16 boxes against the teacher's one person: the audits disagree."""
    cfg = config(media, tmp_path / "data", audit_interval_s=0.5, audit_window=2)
    with Daemon(cfg, adapt_command=adapt_with(media["grid"], 0.95)) as daemon:
        cam = daemon.hub.get("cam0")
        assert cam is not None
        assert wait_until(lambda: any(h["phase"] == "drifted" for h in daemon.countings["cam0"].history), 120)
        doc = counting_doc(daemon)
        assert doc["phase"] in {"drifted", "proven"}  # it may have been proven again by the next round
        events = [h["event"] for h in daemon.countings["cam0"].history]
        assert "the audits fell under the agreement bar" in events
        assert (
            daemon.countings["cam0"].history.index(
                next(h for h in daemon.countings["cam0"].history if h["phase"] == "drifted")
            )
            > 0
        )


def test_weights_short_of_the_bar_keep_the_camera_learning_with_the_teacher(
    media: dict[str, Path], tmp_path: Path
) -> None:
    cfg = config(media, tmp_path / "data")
    with Daemon(cfg, adapt_command=adapt_with(media["grid"], 0.6)) as daemon:
        assert wait_until(lambda: daemon.adapters["cam0"].status.runs >= 2, 120)  # round after round
        assert daemon.pipeline is not None and daemon.pipeline.teacher is not None
        assert wait_until(lambda: daemon.pipeline is not None and daemon.pipeline.teacher.passes > 0, 60)
        assert daemon.pipeline.detect.passes == 0  # SARM never counted it
        doc = counting_doc(daemon)
        assert doc["detector"] == "teacher" and doc["phase"] == "learning"
        assert "needs 0.8" in str(doc["reason"])


def test_a_teacher_that_does_not_load_leaves_sarm_counting_and_health_degraded(
    media: dict[str, Path], tmp_path: Path
) -> None:
    def broken(_cfg: DaemonConfig):  # type: ignore[no-untyped-def]
        raise WeightsError("nanodet-g-416.onnx: truncated file")

    cfg = config(media, tmp_path / "data")
    cfg.cameras[0].adaptation.enabled = False
    with Daemon(cfg, load_teacher=broken) as daemon:
        cam = daemon.hub.get("cam0")
        assert cam is not None
        assert wait_until(lambda: cam.counts.latest is not None, 30)  # counts and video go on
        doc = counting_doc(daemon)
        assert doc["detector"] == "sarm" and "truncated file" in str(doc["reason"])
        health = httpx.get(f"http://127.0.0.1:{daemon.http_port}/api/v1/health", timeout=5).json()
        assert health["status"] == "degraded" and "truncated file" in health["degraded"]["teacher"]


def test_corrupt_adapted_weights_are_dropped_and_the_camera_learns_again(
    media: dict[str, Path], tmp_path: Path
) -> None:
    cfg = config(media, tmp_path / "data", audit_interval_s=3600)
    with Daemon(cfg, adapt_command=adapt_with(media["grid"], 0.95)) as daemon:
        assert wait_until(lambda: daemon.countings["cam0"].phase is CountingPhase.PROVEN, 120)
    site = tmp_path / "data" / "adaptation" / "cam0" / "site.pt"
    site.write_bytes(site.read_bytes()[:1000])  # a disk that lost the file's end
    with Daemon(cfg, adapt_command=adapt_with(media["grid"], 0.6)) as daemon:  # short of the bar now
        cam = daemon.hub.get("cam0")
        assert cam is not None
        assert counting_doc(daemon)["detector"] == "teacher"  # not the proven phase of the lost file
        events = [h["event"] for h in daemon.countings["cam0"].history]
        assert any("did not load" in e or "are gone" in e for e in events), events
        assert wait_until(lambda: cam.counts.latest is not None, 60)  # it counts on, with the teacher
