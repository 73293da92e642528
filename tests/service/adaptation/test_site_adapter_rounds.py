"""``SiteAdapter`` beyond one run: a failed adaptation retried with backoff, the child's signal named,
rounds under ``model.detector: auto`` until the camera is proven, and a child that a killed daemon
left behind ended at the next start. The children are real programs (this interpreter)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import daemon_media as dm
from polling import wait_until

from service.adaptation import SiteAdapter
from service.config.model import AdaptationConfig, AutoConfig
from service.counting import CameraCounting
from service.hub import CameraHub
from service.sources.frame import Frame, LatestFrame
from service.types import AdaptationState, CameraInfo, CountingPhase

SUMMARY = """
import json, shutil, sys
shutil.copy("INIT", "OUT")
after = {"ap50": AP50, "ap": 0.3, "count_mae": MAE, "count_bias": 0.0, "conf": 0.3}
before = {"ap50": 0.5, "ap": 0.2, "count_mae": 2.0, "count_bias": 1.0, "conf": 0.3}
print(json.dumps({"weights": "OUT", "before": before, "after": after, "holdout_frames": 3}))
"""


def program(code: str):  # type: ignore[no-untyped-def]
    def command(
        frames: Path, init: Path, out: Path, work: Path, cfg: AdaptationConfig, until: object = None
    ) -> list[str]:
        code_here = code.replace("OUT", str(out)).replace("INIT", str(init)).replace("FRAMES", str(frames))
        return [sys.executable, "-c", code_here]

    return command


class Camera:
    """A mailbox fed with moving frames on a thread, as a camera's reader would."""

    def __init__(self) -> None:
        self.mailbox = LatestFrame()
        self.hub = CameraHub(CameraInfo("cam0", "cam0", "test"))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._feed, daemon=True)
        self._thread.start()

    def _feed(self) -> None:
        i = 0
        while not self._stop.wait(0.02):
            self.mailbox.put(Frame(dm.moving_frame(i, 96, 96), i, time.monotonic(), time.time()))
            i += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


def adapter_for(tmp_path: Path, code: str, **cfg: object) -> tuple[SiteAdapter, Camera]:
    init = dm.make_tiny_weights(tmp_path / "tiny.pt")
    settings = AdaptationConfig.model_validate({"enabled": True, "frames": 4, "interval_s": 0, **cfg})
    adapter = SiteAdapter("cam0", settings, tmp_path / "adaptation", init, command=program(code))
    return adapter, Camera()


def auto_adapter_for(tmp_path: Path, code: str) -> tuple[SiteAdapter, Camera, CameraCounting]:
    """``adapter_for`` under ``model.detector: auto``: the adapter with its camera's lifecycle."""
    adapter, camera = adapter_for(tmp_path, code, min_gain=0.0)
    counting = CameraCounting("cam0", AutoConfig(), adapter.folder, sarm_conf=0.3, teacher_conf=0.35,
                              teacher_floor=0.2)  # fmt: skip
    adapter.counting = counting
    return adapter, camera, counting


def test_a_failed_adaptation_is_tried_again_after_a_backoff_and_then_adapts(tmp_path: Path) -> None:
    marker = tmp_path / "tried"
    code = f"""
import os, sys, pathlib
m = pathlib.Path({str(marker)!r})
if not m.exists():
    m.write_text("1")
    os.kill(os.getpid(), 9)
""" + SUMMARY.replace("AP50", "0.9").replace("MAE", "0.1")
    adapter, camera = adapter_for(tmp_path, code, retry_min_s=0.5, retry_max_s=1.0)
    try:
        adapter.start(camera.hub, camera.mailbox, lambda path: path, lambda _d: None)
        assert wait_until(lambda: adapter.status.state == AdaptationState.FAILED, 60)
        failed = adapter.status
        assert failed.error is not None and "killed by SIGKILL" in failed.error, failed.error
        assert failed.retries == 1 and failed.next_try_at is not None
        assert "next_try_at" in failed.to_json() and failed.to_json()["next_try_at"] is not None
        assert wait_until(lambda: adapter.status.state == AdaptationState.ADAPTED, 60), adapter.status
        assert adapter.status.retries == 0 and adapter.status.next_try_at is None and adapter.status.runs == 2
        assert adapter.collector.count == 0  # frames deleted after a successful adaptation
    finally:
        adapter.stop()
        camera.close()


def test_a_failing_adaptation_stops_trying_after_max_retries(tmp_path: Path) -> None:
    adapter, camera = adapter_for(tmp_path, "import sys; sys.exit(4)", max_retries=0)
    try:
        adapter.start(camera.hub, camera.mailbox, lambda path: path, lambda _d: None)
        assert wait_until(lambda: adapter.status.state == AdaptationState.FAILED, 60)
        assert adapter.status.next_try_at is None and "exited with 4" in (adapter.status.error or "")
        time.sleep(1.0)  # nothing more happens: it waits for a restart
        assert adapter.status.runs == 1
    finally:
        adapter.stop()
        camera.close()


def test_under_auto_rounds_go_on_until_the_adapted_weights_pass_the_bar(tmp_path: Path) -> None:
    rounds = tmp_path / "rounds"
    code = (
        f"""
import pathlib
r = pathlib.Path({str(rounds)!r})
n = int(r.read_text()) + 1 if r.exists() else 1
r.write_text(str(n))
AP50, MAE = (0.7, 1.0) if n == 1 else (0.92, 0.2)
"""
        + SUMMARY
    )
    adapter, camera, counting = auto_adapter_for(tmp_path, code)
    swapped: list[object] = []
    try:
        adapter.start(camera.hub, camera.mailbox, lambda path: path, swapped.append)
        assert wait_until(lambda: counting.phase is CountingPhase.PROVEN, 90), counting.status
        assert rounds.read_text() == "2" and adapter.status.runs == 2
        assert adapter.status.state == AdaptationState.ADAPTED and len(swapped) == 2
        assert counting.status.agreement.ap50 == 0.92 and counting.status.agreement.frames == 3
        events = [h["event"] for h in counting.history]
        assert (
            "adapted weights short of the bar" in events
            and "adapted weights agree with the teacher" in events
        )
    finally:
        adapter.stop()
        camera.close()


def test_the_next_rounds_frames_are_collected_while_a_round_adapts(tmp_path: Path) -> None:
    """A round short of the bar is followed by the next on frames kept while it ran, at once."""
    log = tmp_path / "rounds.jsonl"
    code = (
        f"""
import json, pathlib, time
log = pathlib.Path({str(log)!r})
n = len(log.read_text().splitlines()) + 1 if log.exists() else 1
frames = sorted(p.stat().st_mtime for p in pathlib.Path("FRAMES").glob("frame_*.jpg"))
time.sleep(1.5)  # the adapter keeps the next round's frames meanwhile
with log.open("a") as fh:
    fh.write(json.dumps({{"round": n, "frames": frames, "ended": time.time()}}) + "\\n")
AP50, MAE = (0.7, 1.0) if n == 1 else (0.92, 0.2)
"""
        + SUMMARY
    )
    adapter, camera, counting = auto_adapter_for(tmp_path, code)
    try:
        adapter.start(camera.hub, camera.mailbox, lambda path: path, lambda detector: None)
        assert wait_until(lambda: counting.phase is CountingPhase.PROVEN, 90), counting.status
        first, second = (json.loads(line) for line in log.read_text().splitlines())
        assert len(first["frames"]) == len(second["frames"]) == 4
        assert max(second["frames"]) < first["ended"]  # all kept while round 1 was still adapting
        assert min(second["frames"]) > max(first["frames"])  # fresh ones, not round 1's
        assert not list((adapter.folder / "frames-next").glob("*.jpg"))  # proven: none kept for later
    finally:
        adapter.stop()
        camera.close()


def test_a_start_ends_the_adaptation_child_a_killed_daemon_left(tmp_path: Path) -> None:
    folder = tmp_path / "adaptation"
    folder.mkdir()
    # a stand-in for `python -m service adapt --source {folder}/frames ...` orphaned by a SIGKILL
    child = subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(120)", "adapt", str(folder / "frames")]
    )
    try:
        (folder / "adapt.pid").write_text(str(child.pid))
        SiteAdapter("cam0", AdaptationConfig(enabled=True), folder, dm.make_tiny_weights(tmp_path / "t.pt"))
        assert child.wait(timeout=10) == -signal.SIGKILL
        assert not (folder / "adapt.pid").exists()
    finally:
        if child.poll() is None:
            os.kill(child.pid, signal.SIGKILL)


PARENT = """
import subprocess, sys, time
from pathlib import Path
from service.adaptation.site import adapt_command
from service.config.model import AdaptationConfig
argv = adapt_command(Path(FRAMES), Path(INIT), Path(OUT), Path(WORK), AdaptationConfig(enabled=True, minutes=5))
child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print(child.pid, flush=True)
time.sleep(300)
"""


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def test_the_real_adaptation_child_ends_when_its_daemon_is_killed(tmp_path: Path) -> None:
    import cv2

    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(4):
        cv2.imwrite(str(frames / f"{i:03d}.png"), dm.moving_frame(i, 96, 96))
    init = dm.make_tiny_weights(tmp_path / "tiny.pt")
    code = (
        PARENT.replace("FRAMES", repr(str(frames)))
        .replace("INIT", repr(str(init)))
        .replace("OUT", repr(str(tmp_path / "site.pt")))
        .replace("WORK", repr(str(tmp_path / "work")))
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    child_pid = 0
    try:
        assert parent.stdout is not None
        child_pid = int(parent.stdout.readline())
        assert wait_until(lambda: _running(child_pid), timeout=10)
        parent.send_signal(signal.SIGKILL)  # the daemon dies without a chance to stop its child
        parent.wait(timeout=10)
        assert wait_until(lambda: not _running(child_pid), timeout=30, interval=0.2)
    finally:
        if parent.poll() is None:
            parent.kill()
        if child_pid and _running(child_pid):
            os.kill(child_pid, signal.SIGKILL)
