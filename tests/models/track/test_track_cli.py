"""``occupancy detect VIDEO --track --json`` and ``occupancy eval --tracks`` on a rendered clip whose
annotations carry door lines and true crossings (``occupancy synth --video``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from models.data.formats import load_dataset
from models.synth.dataset import render_dataset
from models.track import Line, LineCounter
from models.track.files import gt_tracks
from service.cli import main


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 256 px, 60-frame clip (seed 2: four people walk in through door0 by frame 48) -> its JSON."""
    video = tmp_path_factory.mktemp("clip") / "clip.mp4"
    return render_dataset(None, frames=60, size=256, seed=2, video=video, fps=10, people=(6, 10),
                          rooms=("meeting", "office"), progress=False)  # fmt: skip


def _gt_as_results(doc: dict, path: Path, swap_after: int | None = None) -> Path:
    """The ground truth written as tracked results (track_id = person_id; optionally two ids swapped)."""
    out = []
    pids = sorted({a["person_id"] for a in doc["annotations"]})
    frame_of = {im["id"]: im["frame_index"] for im in doc["images"]}
    for a in doc["annotations"]:
        tid = a["person_id"]
        if swap_after is not None and frame_of[a["image_id"]] >= swap_after and tid in pids[:2]:
            tid = pids[1] if tid == pids[0] else pids[0]
        out.append({"image_id": a["image_id"], "bbox": a["bbox"], "score": 1.0, "track_id": tid})
    path.write_text(json.dumps(out))
    return path


def test_clip_has_door_lines_and_crossings_that_the_boxes_agree_with(clip: Path) -> None:
    doc = json.loads(clip.read_text())
    assert [line["id"] for line in doc["lines"]] == ["door0"]
    assert [(c["direction"], c["frame"]) for c in doc["crossings"]] == [
        ("in", 18),
        ("in", 28),
        ("in", 45),
        ("in", 48),
    ]
    assert all(c["image_id"] == f"frame_{c['frame']:06d}" for c in doc["crossings"])
    # the true boxes' centres cross the image line the same way, near the same frames
    raw = doc["lines"][0]
    line = Line(raw["id"], tuple(raw["points"][0]), tuple(raw["points"][1]), raw["in_side"])
    counter = LineCounter(line, hysteresis=2.0)
    frames = []
    for ids, boxes in gt_tracks(load_dataset(clip)):
        frames += [c.frame for c in counter.update(np.asarray(ids), boxes[:, :2]) if c.direction == "in"]
    assert counter.total_out == 0 and len(frames) == 4
    assert all(abs(a - b) <= 8 for a, b in zip(sorted(frames), [18, 28, 45, 48], strict=True))


def test_eval_tracks_of_the_truth_is_perfect(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = json.loads(clip.read_text())
    dt = _gt_as_results(doc, tmp_path / "dt.json")
    assert main(["eval", "--tracks", "--gt", str(clip), "--dt", str(dt), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["mota"] == pytest.approx(1.0) and out["idf1"] == pytest.approx(1.0) and out["id_switches"] == 0
    assert out["crossings"] == 4 and out["crossings_found"] == 4 and out["crossings_extra"] == 0
    assert out["lines"]["door0"]["dt_in"] == 4


def test_eval_tracks_sees_an_identity_swap(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = json.loads(clip.read_text())
    dt = _gt_as_results(doc, tmp_path / "dt.json", swap_after=25)
    assert main(["eval", "--tracks", "--gt", str(clip), "--dt", str(dt), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["id_switches"] == 2 and out["idf1"] < 1.0


def test_eval_tracks_rejects_results_without_track_ids(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "dt.json"
    bad.write_text(json.dumps([{"image_id": "frame_000000", "bbox": [1, 2, 3, 4, 5], "score": 0.9}]))
    assert main(["eval", "--tracks", "--gt", str(clip), "--dt", str(bad), "--json"]) == 2
    err = capsys.readouterr().err
    assert "dt.json: [0].track_id" in err and len(err.strip().splitlines()) == 1
    bad.write_text(json.dumps([{"image_id": "nope", "bbox": [1, 2, 3, 4, 5], "score": 0.9, "track_id": 1}]))
    assert main(["eval", "--tracks", "--gt", str(clip), "--dt", str(bad)]) == 2
    assert "unknown image id 'nope'" in capsys.readouterr().err


def test_detect_track_json_on_the_video(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    video = clip.with_suffix(".mp4")
    assert main(["detect", str(video), "--track", "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    assert results, "the shipped detector finds people in the clip"
    assert all(isinstance(r["track_id"], int) and r["track_id"] > 0 for r in results)
    assert {r["image_id"] for r in results} <= {f"frame_{i:06d}" for i in range(60)}
    frames: dict[str, list[int]] = {}
    for r in results:
        frames.setdefault(r["image_id"], []).append(r["track_id"])
    assert all(len(ids) == len(set(ids)) for ids in frames.values())  # one box per track per frame
    # and the results score as tracks (the figures on real clips are in BENCHMARKS.md)
    dt = tmp_path / "dt.json"
    dt.write_text(json.dumps(results))
    assert main(["eval", "--tracks", "--gt", str(clip), "--dt", str(dt), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"mota", "idf1", "id_switches"} <= set(out) and out["idf1"] > 0.3


def test_replay_jittered_truth_with_and_without_the_colour_cue(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from models.track import replay

    figures = {}
    for name, extra in (("colours", []), ("motion", ["--no-appearance"])):
        out = tmp_path / f"{name}.json"
        assert replay.main([str(clip), "--jitter", "3", "--out", str(out), *extra]) == 0  # decodes clip.mp4
        results = json.loads(out.read_text())
        assert results and all(r["track_id"] > 0 for r in results)
        assert main(["eval", "--tracks", "--gt", str(clip), "--dt", str(out), "--json"]) == 0
        figures[name] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    print({k: round(v["idf1"], 3) for k, v in figures.items()})
    assert figures["colours"]["idf1"] > 0.5 and figures["motion"]["idf1"] > 0.5
    # no video next to the ground truth: a clear error, unless motion only
    lonely = tmp_path / "lonely.json"
    lonely.write_text(clip.read_text())
    with pytest.raises(SystemExit):
        replay.main([str(lonely), "--out", str(tmp_path / "x.json")])
    assert replay.main([str(lonely), "--out", str(tmp_path / "x.json"), "--no-appearance"]) == 0
