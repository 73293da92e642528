"""``occupancy serve`` as a real process, stopped with SIGTERM and started again on the same history
file: the door line's in/out totals go on from the stored ones and the crossing and visit history of
the first run is still served. The source is a rendered clip (``occupancy synth --video``) whose JSON
gives the door's counting line and its true crossings; the shipped detector and the tracker count
them (a real uvicorn server, real SQLite, loopback only)."""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

from children import REPO, Child
from polling import wait_until

CAMERA = "entrance"
FRAMES, SIZE, SEED = 40, 384, 3
"""Seed 3's clip: a person comes in through door0 at frame 10 (4 s a loop at 10 fps)."""
WAIT_S = 240.0
"""Generous: the detector shares two loaded cores with the video encoder."""
SETTLE_S = 5.0
"""History rows older than this are final: tracking.zone_exit_after_s (2 s) plus commits (0.2 s)."""


def settled() -> float:
    """The time before which the history no longer changes (epoch seconds)."""
    return time.time() - SETTLE_S


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    root = tmp_path_factory.mktemp("door")
    video = root / "door.mp4"
    subprocess.run(
        [sys.executable, "-m", "service", "synth", "--video", str(video), "--frames", str(FRAMES),
         "--size", str(SIZE), "--seed", str(SEED), "--fps", "10", "--people", "3-6", "--quiet"],
        cwd=REPO, check=True, capture_output=True,
    )  # fmt: skip
    truth = json.loads(video.with_suffix(".json").read_text())
    assert truth["crossings"], "the clip should have a true door crossing"
    return video, truth


def walker_zone(truth: dict[str, Any], pad: float = 12.0) -> list[list[float]]:
    """A rectangle around the path of the person who crosses first, up to a few frames after the
    crossing: they walk through it and leave it, so a visit completes in every loop of the clip."""
    first = truth["crossings"][0]
    frames = {im["id"]: i for i, im in enumerate(truth["images"])}
    path = [
        a["bbox"][:2]
        for a in truth["annotations"]
        if a.get("person_id") == first["person_id"] and frames[a["image_id"]] <= first["frame"] + 5
    ]
    xs, ys = [p[0] for p in path], [p[1] for p in path]
    x0, y0 = max(0.0, min(xs) - pad), max(0.0, min(ys) - pad)
    x1, y1 = min(SIZE, max(xs) + pad), min(SIZE, max(ys) + pad)
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def write_config(tmp_path: Path, video: Path, truth: dict[str, Any]) -> Path:
    door = next(line for line in truth["lines"] if line["id"] == truth["crossings"][0]["line"])
    camera = {
        "id": CAMERA,
        "source": str(video),
        "loop": True,
        "lines": [{"id": "door", "points": door["points"], "in_side": door["in_side"]}],
        "zones": [{"id": "hall", "type": "polygon", "points": walker_zone(truth)}],
    }
    config = {
        "cameras": [camera],
        "data_dir": str(tmp_path / "data"),
        "http": {"host": "127.0.0.1", "port": 0},
        "zenoh": {"enabled": False},
        "store": {"flush_interval_s": 0.2},
        "model": {"detector": "sarm", "threads": 1},
    }
    path = tmp_path / "daemon.yaml"
    path.write_text(json.dumps(config))  # JSON is YAML
    return path


class Daemon(Child):
    """``occupancy serve --config FILE``; ``url`` from the ``serving http://...`` line it prints."""

    def __init__(self, config: Path) -> None:
        super().__init__([sys.executable, "-m", "service", "serve", "--config", str(config)])

    def start(self, timeout: float = 15.0) -> Daemon:
        super().start(timeout)
        assert self.first_line.startswith("serving http://"), (self.first_line, self.stderr_tail())
        self.url = self.first_line.split()[1].rstrip("/")
        return self

    def get(self, path: str, **params: float) -> Any:
        r = httpx.get(self.url + path, params=params, timeout=10)
        assert r.status_code == 200, r.text
        return r.json()

    def totals(self) -> tuple[int, int] | None:
        """The door's (in, out) as of the latest pass; None before the first pass."""
        lines = self.get(f"/api/v1/cameras/{CAMERA}/lines")["lines"]
        return (lines[0]["in"], lines[0]["out"]) if lines else None

    def crossings(self, since: float, until: float) -> dict[str, Any]:
        return self.get(f"/api/v1/cameras/{CAMERA}/lines/door/history", since=since, until=until)

    def visits(self, since: float, until: float) -> dict[str, Any]:
        return self.get(f"/api/v1/cameras/{CAMERA}/zones/hall/history", since=since, until=until)

    def terminate(self) -> int:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(30)


@pytest.mark.slow
def test_line_totals_and_history_survive_a_restart(clip: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    video, truth = clip
    config = write_config(tmp_path, video, truth)
    t0 = time.time() - 60.0  # the history windows start well before the first run

    first = Daemon(config).start()
    try:
        counted = wait_until(lambda: (t := first.totals()) is not None and sum(t) >= 1, WAIT_S, 0.25)
        assert counted, f"no crossing counted: {first.stderr_tail()}"
        # history rows are final SETTLE_S after their time (a visit ends when the person has been
        # gone tracking.zone_exit_after_s, then the batch is committed)
        assert wait_until(
            lambda: first.crossings(t0, settled())["crossings"] and first.visits(t0, settled())["visits"],
            WAIT_S,
            0.25,
        ), f"no crossing and visit in the history: {first.stderr_tail()}"
        cutoff = settled()
        crossings_before = first.crossings(t0, cutoff)["crossings"]
        visits_before = first.visits(t0, cutoff)["visits"]
        before_totals = first.totals()
        assert first.terminate() == 0, first.stderr_tail()
    finally:
        first.stop()
    assert before_totals is not None

    db = sqlite3.connect(tmp_path / "data" / "history.sqlite3")
    try:
        stored_in, stored_out = db.execute(
            "SELECT total_in, total_out FROM line_totals WHERE camera = ? AND line = 'door'", (CAMERA,)
        ).fetchone()
        stored_rows = dict(
            db.execute("SELECT direction, COUNT(*) FROM line_crossings GROUP BY direction").fetchall()
        )
    finally:
        db.close()
    # SIGTERM loses nothing: the stored totals are at least what was served, and every counted
    # crossing of the run (the totals started from zero) is a row of the crossing history
    assert stored_in >= before_totals[0] and stored_out >= before_totals[1]
    assert (stored_rows.get("in", 0), stored_rows.get("out", 0)) == (stored_in, stored_out)

    restart = time.time()
    second = Daemon(config).start()
    try:
        assert wait_until(lambda: second.totals() is not None, WAIT_S, 0.1), second.stderr_tail()

        def consistent() -> bool:
            """The served totals are the stored ones plus what this run counted (its history rows)."""
            totals = second.totals()
            new = second.crossings(restart, time.time() + 1)["summary"]
            assert totals is not None
            return totals == (stored_in + new["in"], stored_out + new["out"])

        assert wait_until(consistent, 30.0, 0.25), (second.totals(), (stored_in, stored_out))
        totals = second.totals()
        assert totals is not None and totals[0] >= stored_in and totals[1] >= stored_out
        crossings_after = second.crossings(t0, cutoff)["crossings"]
        visits_after = second.visits(t0, cutoff)["visits"]
        assert second.terminate() == 0, second.stderr_tail()
    finally:
        second.stop()
    assert crossings_after == crossings_before and len(crossings_before) >= 1
    assert visits_after == visits_before and len(visits_before) >= 1
    assert all(v["dwell_s"] >= 0 for v in visits_after)
