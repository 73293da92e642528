"""``SiteAdapter``: one camera's label-free site adaptation, run by the daemon in the background.

The loop, on its own thread, for a camera with ``adaptation.enabled``:

1. **collecting**: every ``interval_s`` it looks at the camera's newest decoded frame (the detection
   worker's mailbox, read without taking it and without a copy) and keeps it when it differs from the
   last one kept (``FrameCollector``), until ``frames`` are on disk;
2. **adapting**: it runs ``python -m service adapt`` on them in a child process at niceness ``nice``
   with ``threads`` threads (so it takes only CPU the daemon leaves, and a crash or an out-of-memory
   kill there never touches the daemon): the teacher labels the frames, the camera's starting weights
   are fine-tuned within ``minutes``, and their agreement with the teacher on held-back frames is
   measured before and after;
3. **adapted** or **rejected**: when the adapted weights beat the starting ones by ``min_gain`` AP50
   (under auto: pass the bar, or come nearer it: ``service.counting.nearer_the_bar``) they become the camera's (``site.pt``; swapped between two detection
   passes, video and counts go on) and the frames are deleted (``keep_frames`` keeps them), else the
   camera keeps its weights; **failed** when the process failed: tried again after ``retry_min_s``,
   doubling up to ``retry_max_s``, at most ``max_retries`` times in a row;
4. after ``repeat_h`` hours (when set) it collects fresh frames and adapts again.

Under ``model.detector: auto`` the adapter reports each round's agreement to the camera's lifecycle
(``counting``, ``service.counting.CameraCounting``): at the bar the camera is proven and SARM counts
it; short of it, another round starts at once on fresh frames, from the best weights so far
(``site.pt`` once there is one), so the camera keeps learning until it is proven; a drift
(:meth:`SiteAdapter.relearn`) starts a round again. The child runs with ``--parent-pid`` (it ends
when the daemon does, even by SIGKILL) and its pid in ``adapt.pid``: a start that finds a child of a
killed daemon still running on the folder ends it first.

While a round adapts under auto, the next round's frames are collected into ``frames-next/``: a
round short of the bar is followed by the next at once (they are deleted once the camera is proven).

Everything lives in ``{data_dir}/adaptation/{camera}/``: ``frames/``, ``site.pt``, ``status.json``,
``adapt.log`` (the child's output). A restart runs ``site.pt`` again when it was adapted from the
weights the camera starts from now (the file records their checksum, or ``status.json`` records the
chain of rounds that led to it from them), and does not run a rejected
adaptation of them again (until ``repeat_h``); a failed or interrupted one is tried again at once
from the frames on disk, and so is everything when the configured weights changed.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from clients.backoff import Backoff
from models.errors import WeightsError
from models.train.adapt import AdaptConfig
from models.weights import WeightsMeta, load_weights
from service.adaptation.collector import FrameCollector
from service.adaptation.lifeline import stale_child
from service.config.model import AdaptationConfig, AutoConfig
from service.counting import AuditFrame, CameraCounting, nearer_the_bar
from service.hub import CameraHub
from service.sources.frame import LatestFrame
from service.types import AdaptationState, AdaptationStatus, Agreement

log = logging.getLogger(__name__)

STOP_GRACE_S = 2.0
"""A child process still running at shutdown gets SIGTERM, then SIGKILL after this long."""
ERROR_CHARS = 300
"""Longest error text kept in the status."""

AdaptCommand = Callable[[Path, Path, Path, Path, AdaptationConfig, AutoConfig | None], list[str]]
"""``(frames folder, starting weights, output file, work folder, settings, lifecycle bar or None) ->
argv`` of the child."""


def adapt_command(
    frames: Path, init: Path, out: Path, work: Path, cfg: AdaptationConfig, until: AutoConfig | None = None
) -> list[str]:
    """The ``occupancy adapt`` command line the adapter runs (the daemon's own interpreter); with
    ``until`` (the camera's lifecycle) the fine-tuning stops as soon as its AP50 bar is reached."""
    argv = [
        sys.executable, "-m", "service", "adapt",
        "--source", str(frames), "--weights", str(init), "--out", str(out), "--work", str(work),
        "--minutes", f"{cfg.minutes:g}", "--threads", str(cfg.threads), "--max-frames", str(cfg.frames),
        "--min-change", "0", "--no-progress", "--json", "--parent-pid", str(os.getpid()),
    ]  # fmt: skip
    if cfg.burst > 1 and (frames / "bursts").is_dir():
        argv += ["--bursts", str(frames / "bursts")]
    if until is not None:
        argv += ["--until-ap50", f"{until.min_agreement:g}"]
    return argv


def _agreement(figures: dict[str, Any], frames: int) -> Agreement:
    """An ``occupancy adapt --json`` summary's ``before`` or ``after`` as an ``Agreement``."""
    bias = figures.get("count_bias")
    return Agreement(
        float(figures["ap50"]),
        float(figures.get("count_mae", "nan")),
        frames,
        float(bias) if bias is not None else None,
    )


def _metadata(weights: Path) -> WeightsMeta | None:
    """A weights file's metadata (None when it does not load)."""
    try:
        return load_weights(weights)[1]
    except (WeightsError, OSError):
        return None


def adapted_from(weights: Path) -> str | None:
    """The checksum of the weights ``weights`` was adapted from (None: not an adapted file, or unreadable)."""
    meta = _metadata(weights)
    record = meta.recipe.get("adapt") if meta is not None and isinstance(meta.recipe, dict) else None
    return str(record["init_sha256"]) if isinstance(record, dict) and "init_sha256" in record else None


def held_back_agreement(weights: Path) -> Agreement | None:
    """The agreement with the teacher an adapted weights file recorded on its held-back frames
    (``recipe["adapt"]["after"]``); None for a file that is not adapted or does not load."""
    meta = _metadata(weights)
    record = meta.recipe.get("adapt") if meta is not None and isinstance(meta.recipe, dict) else None
    if not isinstance(record, dict):
        return None
    after = record.get("after")
    if not isinstance(after, dict) or "ap50" not in after or "count_mae" not in after:
        return None
    return Agreement(
        float(after["ap50"]),
        float(after["count_mae"]),
        int(record.get("holdout_frames", 0)),
        float(after["count_bias"]) if "count_bias" in after else None,
    )


def weights_checksum(weights: Path) -> str | None:
    """``meta.sha256`` of a weights file (None when it does not load)."""
    meta = _metadata(weights)
    return meta.sha256 if meta is not None else None


class SiteAdapter:
    """The background adaptation of one camera (see the module docstring).

    Args:
        camera_id: the camera; cfg: its ``adaptation`` section.
        folder: its folder (``{data_dir}/adaptation/{camera}``), created.
        init: the weights the camera starts from (its own, else ``model.weights``, else the default).
        command: builds the child's argv (``adapt_command``; tests may run another real program).

    ``weights_to_run(init)`` says which file the camera should run; ``start(cam, mailbox, load,
    swap)`` starts the thread, with ``load(path) -> detector`` and ``swap(detector)`` for the switch.
    """

    def __init__(
        self,
        camera_id: str,
        cfg: AdaptationConfig,
        folder: Path,
        init: Path,
        *,
        command: AdaptCommand = adapt_command,
        slots: threading.Semaphore | None = None,
    ) -> None:
        self.camera_id, self.cfg, self.folder, self.init, self.command = camera_id, cfg, folder, init, command
        self.slots = slots
        """Shared by every camera's adapter: how many adaptation processes may run at once."""
        folder.mkdir(parents=True, exist_ok=True)
        self.site = folder / "site.pt"
        self.pid_file = folder / "adapt.pid"
        self._end_stale_child()
        self.collector, self.upcoming = (
            FrameCollector(
                folder / name,
                needed=cfg.frames,
                min_change=cfg.min_change,
                max_bytes=cfg.max_bytes,
                burst=cfg.burst,
                holdout=AdaptConfig().holdout,
                burst_all=cfg.burst_all,
            )
            for name in ("frames", "frames-next")
        )
        """Under auto, the next round's frames, collected while a round adapts (so a round short of
        the bar is followed by the next at once, not after collecting again)."""
        self.counting: CameraCounting | None = None
        """The camera's auto lifecycle (set before ``start``); None outside ``model.detector: auto``."""
        self._stop = threading.Event()
        self._restart = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"adapt-{camera_id}", daemon=True)
        self._process: subprocess.Popen[bytes] | None = None
        self._cam: CameraHub | None = None
        self._mailbox: LatestFrame | None = None
        self._load: Callable[[Path], Any] | None = None
        self._swap: Callable[[Any], None] | None = None
        self._init_checksum = weights_checksum(init)
        self._site_checksum: str | None = weights_checksum(self.site) if self.site.is_file() else None
        self._retry = Backoff(cfg.retry_min_s, cfg.retry_max_s)
        self.status = self._restored_status()
        if self.status.state != AdaptationState.ADAPTED:
            self._site_checksum = None  # a site.pt of other starting weights is not built on

    # -- state on disk ----------------------------------------------------------------------------
    def _restored_status(self) -> AdaptationStatus:
        """What ``status.json`` and ``site.pt`` say, for the weights the camera starts from now: adapted
        when ``site.pt`` was adapted from them; rejected when the last run from them was (it is not
        run again until ``repeat_h``); else collecting (a full set of frames adapts at once, so a run
        that failed or was cut by a stop is tried again)."""
        saved = self._read_status()
        runs = int(saved.get("runs", 0))
        kept: dict[str, Any] = {k: saved.get(k) for k in ("started_at", "finished_at", "before", "after")}
        frames, now = self.collector.count, time.time()
        if self._site_belongs(saved):
            return AdaptationStatus(AdaptationState.ADAPTED, frames, self.cfg.frames, now, **kept,
                                    weights=str(self.site), runs=max(runs, 1))  # fmt: skip
        if saved.get("state") == "rejected" and saved.get("init_sha256") == self._init_checksum:
            return AdaptationStatus(AdaptationState.REJECTED, frames, self.cfg.frames, now, **kept, runs=runs)
        return AdaptationStatus(AdaptationState.COLLECTING, frames, self.cfg.frames, now, runs=runs)

    def _site_belongs(self, saved: dict[str, Any]) -> bool:
        """Whether ``site.pt`` was adapted from the weights the camera starts from now: directly (its
        metadata's ``init_sha256``) or through rounds the status recorded (``site_sha256``)."""
        if not self.site.is_file():
            return False
        if adapted_from(self.site) == self._init_checksum:
            return True
        return saved.get("init_sha256") == self._init_checksum and saved.get(
            "site_sha256"
        ) == weights_checksum(self.site)

    def _end_stale_child(self) -> None:
        """End an adaptation child a killed daemon left running on this folder (its ``adapt.pid``)."""
        pid = stale_child(self.pid_file, str(self.folder))
        if pid is not None:
            log.warning(
                "camera %s: ending the adaptation process %d a previous run left", self.camera_id, pid
            )
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        self.pid_file.unlink(missing_ok=True)

    def _read_status(self) -> dict[str, Any]:
        try:
            doc = json.loads((self.folder / "status.json").read_text())
        except (OSError, ValueError):
            return {}
        return doc if isinstance(doc, dict) else {}

    def _set(self, status: AdaptationStatus) -> None:
        self.status = status
        if self._cam is not None:
            self._cam.adaptation = status
        doc = {
            "state": str(status.state), "frames": status.frames, "started_at": status.started_at,
            "finished_at": status.finished_at, "before": status.before, "after": status.after,
            "weights": status.weights, "error": status.error, "runs": status.runs,
            "retries": status.retries, "next_try_at": status.next_try_at,
            "init_sha256": self._init_checksum, "site_sha256": self._site_checksum,
        }  # fmt: skip
        partial = self.folder / "status.json.part"
        try:
            partial.write_text(json.dumps(doc))
            os.replace(partial, self.folder / "status.json")
        except OSError as err:  # a full disk costs the record, not the adaptation
            log.warning("camera %s: adaptation status not saved: %s", self.camera_id, err)

    # -- what runs ----------------------------------------------------------------------------------
    def weights_to_run(self, init: Path | None = None) -> Path:
        """The file the camera should run when it starts from ``init`` (default: the current one):
        ``site.pt`` while it is adapted from that file's content, else ``init``; when ``init``'s
        content changed (new configured weights) the adaptation starts over from the frames on disk."""
        if init is not None:
            self.init = init
        checksum = self._init_checksum if init is None else weights_checksum(self.init)
        if checksum == self._init_checksum:  # an adapted site.pt was adapted from this content
            adapted = self.status.state == AdaptationState.ADAPTED and self.site.is_file()
            return self.site if adapted else self.init
        self._init_checksum = checksum
        self._site_checksum = None
        self._restart.set()
        self._end_process()
        self._set(AdaptationStatus(AdaptationState.COLLECTING, self.collector.count, self.cfg.frames,
                                   time.time(), runs=self.status.runs))  # fmt: skip
        return self.init

    def discard_site(self, reason: str) -> None:
        """``site.pt`` does not load (corrupt): remove it and learn again from the starting weights."""
        log.error("camera %s: adapted weights %s dropped: %s", self.camera_id, self.site, reason)
        self.site.unlink(missing_ok=True)
        self._site_checksum = None
        self._set(AdaptationStatus(AdaptationState.COLLECTING, self.collector.count, self.cfg.frames,
                                   time.time(), error=f"adapted weights dropped: {reason}"[:ERROR_CHARS],
                                   runs=self.status.runs))  # fmt: skip
        if self.counting is not None:
            self.counting.forget(f"the adapted weights did not load: {reason}")

    def relearn(self, reason: str = "") -> None:
        """Collect fresh frames and adapt again from the weights the camera runs (after a drift)."""
        self.collector.clear()
        self.upcoming.clear()
        self._set(AdaptationStatus(AdaptationState.COLLECTING, 0, self.cfg.frames, time.time(),
                                   runs=self.status.runs, error=None))  # fmt: skip
        self._restart.set()
        log.warning("camera %s: learning the camera again%s", self.camera_id, f": {reason}" if reason else "")

    def on_drift(self, disagreeing: list[AuditFrame]) -> None:
        """The lifecycle's drift: learn again (from the frames the camera shows from now on)."""
        self.relearn(f"{len(disagreeing)} audited frames disagree with the teacher")

    def _start_from(self) -> Path:
        """The weights a round starts from: the best so far (``site.pt`` while it belongs), else ``init``."""
        return self.site if self._site_checksum is not None and self.site.is_file() else self.init

    # -- thread -----------------------------------------------------------------------------------
    def start(
        self, cam: CameraHub, mailbox: LatestFrame, load: Callable[[Path], Any], swap: Callable[[Any], None]
    ) -> None:
        self._cam, self._mailbox, self._load, self._swap = cam, mailbox, load, swap
        cam.adaptation = self.status
        self._thread.start()

    def request_stop(self) -> None:
        """Tell the thread to stop and the child process (if any) to terminate; returns at once."""
        self._stop.set()
        self._end_process()

    def stop(self) -> None:
        """Stop the thread and any child process (the frames stay for the next start)."""
        self.request_stop()
        if self._thread.is_alive():
            self._thread.join(timeout=STOP_GRACE_S)
        process = self._process
        if process is not None and process.poll() is None:
            process.kill()  # it ignored SIGTERM
            self._thread.join(timeout=1.0)

    def alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._restart.clear()
            state = self.status.state
            if state == AdaptationState.COLLECTING:
                self._collect()
            elif state == AdaptationState.ADAPTING:
                self._adapt()
            else:
                self._wait_to_repeat()

    def _collect(self) -> None:
        seen = -1
        while not self._stop.is_set() and not self._restart.is_set() and not self.collector.full:
            frame = self._mailbox.peek() if self._mailbox is not None else None
            if frame is not None and frame.index != seen:
                seen = frame.index
                try:
                    kept = self.collector.offer(frame.image)
                except OSError as err:  # a full or read-only data dir: try again later
                    self._set(
                        replace(self.status, updated_at=time.time(), error=f"cannot keep a frame: {err}")
                    )
                    self._stop.wait(max(10.0, self.cfg.interval_s))
                    continue
                if kept:
                    self._set(
                        replace(self.status, frames=self.collector.count, updated_at=time.time(), error=None)
                    )
                    self._stop.wait(self._gap(self.collector))
                    continue
            self._stop.wait(min(1.0, max(0.05, self._gap(self.collector))))
        if self.collector.full and not self._stop.is_set() and not self._restart.is_set():
            self._set(replace(self.status, state=AdaptationState.ADAPTING, frames=self.collector.count,
                              updated_at=time.time(), started_at=time.time(), error=None))  # fmt: skip

    def _adapt(self) -> None:
        if self.slots is None:
            self._run_child()
            return
        while not self.slots.acquire(timeout=1.0):  # another camera adapts: wait for its turn
            if self._stop.is_set() or self._restart.is_set():
                return
        try:
            self._run_child()
        finally:
            self.slots.release()

    def _run_child(self) -> None:
        out = self.folder / "site-new.pt"
        work = self.folder / "work"
        shutil.rmtree(work, ignore_errors=True)
        out.unlink(missing_ok=True)
        until = self.counting.cfg if self.counting is not None else None
        argv = self.command(self.collector.folder, self._start_from(), out, work, self.cfg, until)
        env = {**os.environ, "OMP_NUM_THREADS": str(self.cfg.threads)}
        log.warning("camera %s: adapting the weights to this camera (%d frames, %g min)",
                    self.camera_id, self.collector.count, self.cfg.minutes)  # fmt: skip
        try:
            with open(self.folder / "adapt.log", "wb") as logfile:
                self._process = subprocess.Popen(
                    argv, stdout=subprocess.PIPE, stderr=logfile, stdin=subprocess.DEVNULL, env=env
                )
                # the child starts single-threaded, so the threads it makes inherit its niceness
                with contextlib.suppress(OSError):
                    os.setpriority(os.PRIO_PROCESS, self._process.pid, self.cfg.nice)
                with contextlib.suppress(OSError):
                    self.pid_file.write_text(str(self._process.pid))
                stdout = self._wait_for_child(self._process)
                code = self._process.returncode
        except OSError as err:
            self._finish(AdaptationState.FAILED, error=f"cannot run the adaptation: {err}")
            return
        finally:
            self._process = None
            self.pid_file.unlink(missing_ok=True)
            shutil.rmtree(work, ignore_errors=True)
        if self._stop.is_set() or self._restart.is_set():
            out.unlink(missing_ok=True)
            return  # interrupted: the next start adapts again from the frames on disk
        if code != 0:
            self._finish(AdaptationState.FAILED, error=self._failure(code))
            return
        try:
            summary = json.loads(stdout.decode(errors="replace").strip().splitlines()[-1])
            before, after = dict(summary["before"]), dict(summary["after"])
            frames = int(summary.get("holdout_frames", 0))
            agreement, started = (_agreement(figures, frames) for figures in (after, before))
            gain = float(after["ap50"]) - float(before["ap50"])
        except (ValueError, IndexError, KeyError, TypeError):
            self._finish(AdaptationState.FAILED, error="the adaptation printed no summary (see adapt.log)")
            return
        if self.counting is not None:  # under auto: kept when nearer the bar (it may be at its AP50)
            better = self.counting.passes(agreement) or nearer_the_bar(started, agreement, self.cfg.min_gain)
        else:
            better = gain >= self.cfg.min_gain
        if not better:
            out.unlink(missing_ok=True)
            log.warning("camera %s: adapted weights not used: AP50 agreement %.3f -> %.3f (min gain %.3f)",
                        self.camera_id, before["ap50"], after["ap50"], self.cfg.min_gain)  # fmt: skip
            self._finish(AdaptationState.REJECTED, before=before, after=after)
            self._next_round(agreement)
            return
        try:
            detector = self._load(out) if self._load is not None else None
        except Exception as err:
            out.unlink(missing_ok=True)
            self._finish(AdaptationState.FAILED, error=f"the adapted weights do not load: {err}")
            return
        os.replace(out, self.site)
        self._site_checksum = weights_checksum(self.site)
        if self._swap is not None and detector is not None:
            self._swap(detector)
        log.warning("camera %s: now runs its adapted weights: AP50 agreement %.3f -> %.3f",
                    self.camera_id, before["ap50"], after["ap50"])  # fmt: skip
        if not self.cfg.keep_frames:
            self.collector.clear()
        self._finish(AdaptationState.ADAPTED, before=before, after=after, weights=str(self.site))
        self._next_round(agreement)

    def _wait_for_child(self, process: subprocess.Popen[bytes]) -> bytes:
        """The child's stdout once it exits; meanwhile, under auto, the next round's frames are
        collected (``upcoming``), one every ``interval_s``."""
        seen = -1
        while True:
            try:
                stdout, _ = process.communicate(timeout=max(0.05, self._gap(self.upcoming)))
                return stdout
            except subprocess.TimeoutExpired:
                pass  # communicate() may be called again: no output is lost
            frame = self._mailbox.peek() if self._mailbox is not None else None
            if self.counting is None or frame is None or frame.index == seen or self.upcoming.full:
                continue
            seen = frame.index
            with contextlib.suppress(OSError):  # a full disk: the next round collects them itself
                self.upcoming.offer(frame.image)

    def _gap(self, collector: FrameCollector) -> float:
        """Seconds to wait after a kept frame: the burst's gap while one is open, else ``interval_s``."""
        return self.cfg.burst_gap_s if collector.in_burst else self.cfg.interval_s

    def _next_round(self, agreement: Agreement) -> None:
        """Under auto: tell the lifecycle how the round went; short of the bar, learn on from fresh
        frames: those collected during the round, and more when they are too few."""
        if self.counting is None or self.counting.adapted(agreement):
            self.upcoming.clear()
            return
        self.collector.clear()
        self.collector.take_from(self.upcoming)
        now, full = time.time(), self.collector.full
        self._set(replace(self.status, state=AdaptationState.ADAPTING if full else AdaptationState.COLLECTING,
                          frames=self.collector.count, updated_at=now,
                          started_at=now if full else self.status.started_at))  # fmt: skip

    def _failure(self, code: int) -> str:
        try:
            lines = (self.folder / "adapt.log").read_text(errors="replace").strip().splitlines()
        except OSError:
            lines = []
        last = lines[-1] if lines else "no output"
        if code < 0:
            try:
                how = f"killed by {signal.Signals(-code).name}"
            except ValueError:
                how = f"killed by signal {-code}"
            return f"the adaptation was {how}: {last}"[:ERROR_CHARS]
        return f"the adaptation exited with {code}: {last}"[:ERROR_CHARS]

    def _finish(self, state: AdaptationState, **fields: Any) -> None:
        now = time.time()
        if state == AdaptationState.FAILED:
            retries = self.status.retries + 1
            limit = self.cfg.max_retries
            delay = self._retry.next()
            fields.update(
                retries=retries, next_try_at=None if limit is not None and retries > limit else now + delay
            )
            log.error("camera %s: site adaptation failed: %s (%s)", self.camera_id, fields.get("error"),
                      "no more tries until a restart" if fields["next_try_at"] is None
                      else f"trying again in {delay:.0f} s")  # fmt: skip
        else:
            self._retry.reset()
            fields.update(retries=0, next_try_at=None)
        self._set(replace(self.status, state=state, updated_at=now, finished_at=now,
                          runs=self.status.runs + 1, **fields))  # fmt: skip

    def _wait_to_repeat(self) -> None:
        if self.status.state == AdaptationState.FAILED:
            self._wait_to_retry()
            return
        if self.cfg.repeat_h <= 0:
            self._stop.wait(1.0)  # until stopped, or until new weights restart the adaptation
            return
        due = (self.status.finished_at or time.time()) + self.cfg.repeat_h * 3600.0
        if self._stop.wait(min(60.0, max(0.0, due - time.time()))) or time.time() < due:
            return
        self.collector.clear()
        self._set(replace(self.status, state=AdaptationState.COLLECTING, frames=0, updated_at=time.time()))

    def _wait_to_retry(self) -> None:
        """A failed adaptation: try it again at ``next_try_at`` from the frames on disk (collect them
        first if they are gone); never when the tries ran out."""
        due = self.status.next_try_at
        if due is None:
            self._stop.wait(1.0)
            return
        if self._stop.wait(min(1.0, max(0.0, due - time.time()))) or time.time() < due:
            return
        state = AdaptationState.ADAPTING if self.collector.full else AdaptationState.COLLECTING
        self._set(replace(self.status, state=state, updated_at=time.time(), started_at=time.time()))

    def _end_process(self) -> None:
        process = self._process
        if process is not None and process.poll() is None:
            process.terminate()
