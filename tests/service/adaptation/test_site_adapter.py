"""``SiteAdapter`` and ``FrameCollector`` on their own: frames kept on disk and resumed, and what
happens to the camera when the adaptation process fails or its weights are no better.

The child processes here are real programs (this interpreter running a few lines) that end the way
``occupancy adapt`` can: a non-zero exit with a reason on stderr, or a summary whose adapted
agreement is worse. The whole loop with the real ``occupancy adapt`` runs in
``tests/integration/test_daemon_site_adaptation.py``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))

import daemon_media as dm
from polling import wait_until

from service.adaptation import FrameCollector, SiteAdapter
from service.config.model import AdaptationConfig
from service.hub import CameraHub
from service.sources.frame import Frame, LatestFrame
from service.types import AdaptationState, CameraInfo


def _feed(mailbox: LatestFrame, i: int) -> None:
    mailbox.put(Frame(dm.moving_frame(i, 96, 96), i, time.monotonic(), time.time()))


def test_collector_skips_near_duplicates_and_resumes_from_disk(tmp_path: Path) -> None:
    collector = FrameCollector(tmp_path / "frames", needed=3, min_change=2.0)
    still = dm.moving_frame(0, 64, 64)
    assert collector.offer(still)
    assert not collector.offer(still.copy())  # a near-duplicate
    assert collector.skipped == 1
    moved = dm.moving_frame(9, 64, 64)
    assert collector.offer(moved)
    again = FrameCollector(tmp_path / "frames", needed=3, min_change=2.0)  # a restart
    assert again.count == 2 and not again.offer(cv2.add(moved, 1))  # like the last one
    assert again.offer(still) and again.full and not again.offer(np.zeros((64, 64, 3), np.uint8))
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [
        "frame_00000.jpg",
        "frame_00001.jpg",
        "frame_00002.jpg",
    ]
    again.clear()
    assert again.count == 0 and not any((tmp_path / "frames").iterdir())


def _program(code: str):  # type: ignore[no-untyped-def]
    def command(
        frames: Path, init: Path, out: Path, work: Path, cfg: AdaptationConfig, until: object = None
    ) -> list[str]:
        return [sys.executable, "-c", code.replace("OUT", str(out)).replace("INIT", str(init))]

    return command


def _run(tmp_path: Path, code: str, **cfg: object) -> tuple[SiteAdapter, list[object]]:
    init = dm.make_tiny_weights(tmp_path / "tiny.pt")
    settings = AdaptationConfig(enabled=True, frames=4, interval_s=0, **cfg)  # type: ignore[arg-type]
    adapter = SiteAdapter("cam0", settings, tmp_path / "adaptation", init, command=_program(code))
    cam = CameraHub(CameraInfo("cam0", "cam0", "test"))
    mailbox = LatestFrame()
    swapped: list[object] = []
    adapter.start(cam, mailbox, lambda path: path, swapped.append)
    i = 0
    while adapter.status.state == AdaptationState.COLLECTING and i < 200:
        _feed(mailbox, i)
        i += 1
        time.sleep(0.02)
    assert wait_until(
        lambda: adapter.status.state not in {AdaptationState.COLLECTING, AdaptationState.ADAPTING}, 60
    )
    assert cam.adaptation is adapter.status
    return adapter, swapped


def test_a_failing_adaptation_keeps_the_camera_weights_and_says_why(tmp_path: Path) -> None:
    adapter, swapped = _run(
        tmp_path, "import sys; print('out of memory while labelling', file=sys.stderr); sys.exit(3)"
    )
    try:
        assert adapter.status.state == AdaptationState.FAILED and swapped == []
        assert adapter.status.error is not None and "exited with 3" in adapter.status.error
        assert "out of memory while labelling" in adapter.status.error
        assert not adapter.site.exists()
        saved = json.loads((adapter.folder / "status.json").read_text())
        assert saved["state"] == "failed" and saved["runs"] == 1
    finally:
        adapter.stop()
    assert not adapter.alive()
    again = SiteAdapter("cam0", adapter.cfg, adapter.folder, adapter.init)
    assert again.status.state == AdaptationState.COLLECTING and again.collector.full  # tried again at once
    assert again.status.runs == 1


SUMMARY = """
import json, shutil
shutil.copy("INIT", "OUT")
before = {"ap50": 0.6, "ap": 0.3, "count_mae": 1.0, "count_bias": 0.5, "conf": 0.3}
after = {"ap50": AFTER, "ap": 0.3, "count_mae": 1.0, "count_bias": 0.5, "conf": 0.25}
print("wrote OUT")
print(json.dumps({"weights": "OUT", "before": before, "after": after}))
"""


def test_weights_no_better_than_the_running_ones_are_not_used(tmp_path: Path) -> None:
    adapter, swapped = _run(tmp_path, SUMMARY.replace("AFTER", "0.61"), min_gain=0.02)
    try:
        assert adapter.status.state == AdaptationState.REJECTED and swapped == []
        assert adapter.status.after is not None and adapter.status.after["ap50"] == pytest.approx(0.61)
        assert not adapter.site.exists() and not (adapter.folder / "site-new.pt").exists()
    finally:
        adapter.stop()
    again = SiteAdapter("cam0", adapter.cfg, adapter.folder, adapter.init, command=_program(SUMMARY))
    assert again.status.state == AdaptationState.REJECTED  # a restart does not run it again
    assert again.status.after == adapter.status.after and again.collector.full
    other = SiteAdapter("cam0", adapter.cfg, adapter.folder, _other_weights(tmp_path / "other.pt"))
    assert other.status.state == AdaptationState.COLLECTING  # new starting weights: adapt again


def _other_weights(path: Path) -> Path:
    import torch

    from models.net import build_model
    from models.weights import WeightsMeta, save_weights

    torch.manual_seed(1)  # not the state of make_tiny_weights
    model = build_model("sarm-tiny", input_size=128)
    save_weights(path, model, WeightsMeta.for_model(model, conf_threshold=0.3))
    return path


def test_better_weights_are_swapped_in_and_a_new_starting_file_starts_over(tmp_path: Path) -> None:
    adapter, swapped = _run(tmp_path, SUMMARY.replace("AFTER", "0.7"), min_gain=0.02)
    try:
        assert adapter.status.state == AdaptationState.ADAPTED and swapped == [adapter.folder / "site-new.pt"]
        assert adapter.site.is_file() and adapter.status.weights == str(adapter.site)
        # the configured weights change under the running camera: the adapted file belongs to the
        # old ones, so the camera runs the new file and the adaptation starts over
        other = _other_weights(tmp_path / "other.pt")
        assert adapter.weights_to_run(other) == other
        assert adapter.status.state == AdaptationState.COLLECTING and adapter.init == other
    finally:
        adapter.stop()
