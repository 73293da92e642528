"""``occupancy adapt``: frames -> teacher labels -> fine-tuned weights with the adaptation in their metadata."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "teacher"))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))  # cli_args

from cli_args import flags
from teacher_support import person_in_fisheye

from models.change import near_duplicate, thumbnail
from models.train.adapt import distinct_frames, split_holdout, too_few_frames
from models.weights import WeightsMeta, load_weights, save_weights
from service.cli import main


@pytest.fixture(scope="module")
def camera(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of frames from one 'camera': a person walking round, each frame twice (duplicates)."""
    folder = tmp_path_factory.mktemp("camera")
    for i, theta in enumerate(range(0, 360, 45)):
        frame = person_in_fisheye(float(theta), size=384)[0]
        cv2.imwrite(str(folder / f"f{2 * i:02d}.png"), frame)
        cv2.imwrite(str(folder / f"f{2 * i + 1:02d}.png"), frame)  # a near-duplicate
    return folder


@pytest.fixture(scope="module")
def tiny_init(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from models.net import build_model

    torch.manual_seed(0)
    model = build_model("sarm-tiny", input_size=128).eval()
    path = tmp_path_factory.mktemp("init") / "tiny.pt"
    save_weights(path, model, WeightsMeta.for_model(model, input_size=128, conf_threshold=0.5))
    return path


def test_distinct_frames_skips_near_duplicates_and_spreads_the_rest() -> None:
    still = np.zeros((32, 32, 3), np.uint8)
    frames = [(f"s{i}", still) for i in range(5)] + [
        (f"m{i}", np.full((32, 32, 3), 20 * i, np.uint8)) for i in range(1, 11)
    ]
    kept, skipped = distinct_frames(frames, max_frames=4, min_change=2.0)
    assert skipped == 4  # the still frames after the first
    assert len(kept) == 4 and kept[0][0] == "s0" and kept[-1][0] == "m10"


def _room(rng: np.random.Generator, person_at: tuple[int, int]) -> np.ndarray:
    """``[512, 512, 3]`` uint8: a textured room (the same for one ``rng`` seed) and one bright person."""
    room = cv2.resize(
        rng.integers(0, 256, (8, 8)).astype(np.uint8), (512, 512), interpolation=cv2.INTER_CUBIC
    )
    cv2.circle(room, person_at, 40, 255, -1)
    return cv2.cvtColor(room, cv2.COLOR_GRAY2BGR)


def test_people_moving_in_a_dark_room_are_change_and_sensor_noise_in_an_empty_one_is_not() -> None:
    a, b = (_room(np.random.default_rng(0), at) for at in ((150, 150), (330, 300)))
    lit = [thumbnail(x) for x in (a, b)]
    dark = [thumbnail(cv2.convertScaleAbs(x, alpha=0.2)) for x in (a, b)]
    assert float(np.abs(dark[0] - dark[1]).mean()) < 2.0 <= float(np.abs(lit[0] - lit[1]).mean())
    assert not near_duplicate(lit[1], lit[0], 2.0) and not near_duplicate(dark[1], dark[0], 2.0)
    assert near_duplicate(lit[0] + 1.0, lit[0], 2.0)  # the lit room one grey level brighter
    rng = np.random.default_rng(1)
    black = [thumbnail(rng.normal(3.0, 4.0, (1024, 1024, 3)).clip(0, 255).astype(np.uint8)) for _ in range(2)]
    assert near_duplicate(black[1], black[0], 2.0)


def test_holdout_is_spread_and_never_empty() -> None:
    frames = [(str(i), np.zeros((2, 2, 3), np.uint8)) for i in range(10)]
    train, held = split_holdout(frames, 0.2)
    assert [n for n, _ in held] == ["2", "7"] and len(train) == 8
    train, held = split_holdout(frames[:2], 0.2)
    assert len(held) == 1 and len(train) == 1


def test_adapt_end_to_end_writes_weights_with_the_adaptation_recorded(
    camera: Path, tiny_init: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "site.pt"
    options = flags(source=camera, out=out, weights=tiny_init, minutes="0.05", threads="1", holdout="0.25")
    argv = ["adapt", *options, *flags(work=tmp_path / "work", no_progress=True, json=True)]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 8 and summary["skipped_duplicates"] == 8 and summary["holdout_frames"] == 2
    _, meta = load_weights(out)  # a valid weights file (checksum checked)
    assert meta.variant == "sarm-tiny" and meta.input_size == 128
    record = meta.recipe["adapt"]
    assert record["sources"] == [str(camera)] and record["init_sha256"]
    assert record["teacher_people"] >= 6  # the teacher saw the person in most frames
    assert set(record["before"]) >= {"ap50", "count_mae", "conf"} and set(record["after"]) == set(
        record["before"]
    )
    assert record["after"]["conf"] == pytest.approx(meta.conf_threshold)
    assert meta.recipe["epochs_done"] < 10_000  # stopped by the time budget, not by the epoch count
    assert (tmp_path / "work" / "holdout" / "annotations.json").is_file()

    import models

    detector = models.load_detector(out)  # what --weights and model.weights do with it
    assert len(detector.detect(cv2.imread(str(camera / "f00.png")))) >= 0


def test_a_held_back_frame_is_labelled_across_its_burst(
    tiny_init: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The teacher misses the person on held-back frame g02 (black) but sees them in the four frames
    of its burst, two before and two after: its label is the person, filled in between them; the
    burst's frames are not labelled themselves."""
    camera, bursts = tmp_path / "camera", tmp_path / "bursts"
    camera.mkdir()
    for i in range(8):
        frame = person_in_fisheye(45.0 * i, size=384)[0] if i != 2 else np.zeros((384, 384, 3), np.uint8)
        cv2.imwrite(str(camera / f"g{i:02d}.png"), frame)
    (bursts / "g02").mkdir(parents=True)
    for k in (-2, -1, 1, 2):
        cv2.imwrite(str(bursts / "g02" / f"{k:+d}.jpg"), person_in_fisheye(90.0 + 2.0 * k, size=384)[0])
    out, work = tmp_path / "site.pt", tmp_path / "work"
    options = flags(source=camera, out=out, weights=tiny_init, minutes="0.02", threads="1", holdout="0.25")
    argv = ["adapt", *options, *flags(bursts=bursts, work=work, no_progress=True, json=True)]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["holdout_frames"] == 2 and summary["frames"] == 8
    raw, refined = (
        json.loads((work / d / "annotations.json").read_text()) for d in ("holdout", "holdout-counts")
    )
    assert sorted(im["id"] for im in raw["images"]) == ["g02", "g06"]  # the count check's has the burst too
    assert sorted(im["id"] for im in refined["images"]) == [
        "g02",
        "g02~+1",
        "g02~+2",
        "g02~-1",
        "g02~-2",
        "g06",
    ]
    assert not [a for a in raw["annotations"] if a["image_id"] == "g02" and not a["ignore"]]  # the teacher's
    people = [a for a in refined["annotations"] if a["image_id"] == "g02" and not a["ignore"]]
    assert len(people) == 1 and people[0]["source"] == "filled"
    expected = person_in_fisheye(90.0, size=384)[1]  # halfway between the frames either side
    assert (
        np.hypot(people[0]["bbox"][0] - expected[0], people[0]["bbox"][1] - expected[1]) < 0.1 * expected[3]
    )
    _, meta = load_weights(out)
    assert meta.recipe["adapt"]["teacher_filled"] >= 1 and meta.recipe["adapt"]["holdout_count_frames"] == 6


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--minutes", "0"], "minutes"),
        (["--out", "{tmp}/site.onnx"], ".pt"),
        (["--weights", "{tmp}/none.pt"], "--weights"),
        (["--holdout", "1.5"], "holdout"),
        (["--bursts", "{tmp}/no-such-folder"], "--bursts"),
    ],
)
def test_adapt_bad_input_exits_2(
    extra: list[str], message: str, camera: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "adapt",
        "--source",
        str(camera),
        "--out",
        str(tmp_path / "o.pt"),
        *[a.format(tmp=tmp_path) for a in extra],
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_adapt_on_one_scene_says_that_min_change_0_keeps_the_frames(
    tiny_init: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ten consecutive frames of one video (sensor noise only) are near-duplicates of the first: the
    one-line error says so and names the flag that keeps them, before any labelling."""
    folder = tmp_path / "clip"
    folder.mkdir()
    frame = person_in_fisheye(90.0, size=256)[0]
    rng = np.random.default_rng(0)
    for i in range(10):
        noisy = np.clip(frame.astype(np.int16) + rng.integers(-1, 2, frame.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"f{i:02d}.png"), noisy)
    argv = ["adapt", *flags(source=folder, out=tmp_path / "o.pt", weights=tiny_init, no_progress=True)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "need at least 2 distinct frames, got 1 (9 near-duplicates skipped at --min-change 2)" in err
    assert "--min-change 0 keeps them all" in err


def test_too_few_frames_without_near_duplicates_asks_for_more_frames() -> None:
    message = too_few_frames(1, 0, 2.0)
    assert "got 1" in message and "give more frames" in message and "--min-change" not in message


def test_adapt_missing_source_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["adapt", "--source", str(tmp_path / "nope"), "--out", str(tmp_path / "o.pt")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_an_adaptation_study_run_reads_as_a_name_and_typed_fields() -> None:
    from models.train.adapt_study import parse_run

    assert parse_run("fast:lr=0.01,freeze_blocks=0,optimizer=adamw") == (
        "fast",
        {"lr": 0.01, "freeze_blocks": 0, "optimizer": "adamw"},
    )
    assert parse_run("base") == ("base", {})
    for bad in (":lr=1", "x:lr"):
        with pytest.raises(ValueError, match=r"name|key=value"):
            parse_run(bad)
