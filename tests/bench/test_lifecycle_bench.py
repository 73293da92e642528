"""``occupancy bench lifecycle``'s figures and its picture, from samples of a made-up run (the run
itself is the real daemon for many minutes: a benchmark, not a test)."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import cv2
import pytest

from bench.lifecycle import Sample, load_samples, many_summary, plot, summary
from service.errors import UsageError


def run_of(camera: str, proven_at: int, *, truth: int = 6) -> list[Sample]:
    """A camera that counts 9 with the teacher for 2 s, then ``truth``, and is proven at ``proven_at`` s."""
    samples = []
    for t in range(proven_at + 5):
        proven = t >= proven_at
        count = None if t == 0 else (9 if t < 3 else truth)
        samples.append(
            Sample(
                float(t),
                camera,
                "proven" if proven else "learning",
                "sarm" if proven else "teacher",
                0.9 if proven else None,
                count,
                truth if t % 2 else None,
                "adapted" if proven else "adapting",
            )
        )
    return samples


def test_the_summary_times_the_first_count_the_first_good_count_and_proven() -> None:
    result = summary(run_of("cam0", 10))
    assert result["first_count_s"] == 1.0
    assert result["first_labelled_count_s"] == 1.0
    assert result["first_within_1_s"] == 3.0  # t=1 is unlabelled, t=3 the first labelled count of 6
    assert result["proven_s"] == 10.0
    assert result["final_phase"] == "proven" and result["final_agreement_ap50"] == 0.9
    teacher, sarm = result["by_detector"]["teacher"], result["by_detector"]["sarm"]
    assert teacher["labelled_counts"] == 5 and teacher["count_mae"] == 0.6 and teacher["within_1"] == 0.8
    assert sarm["labelled_counts"] == 2 and sarm["count_mae"] == 0.0


def test_several_cameras_are_all_proven_when_the_last_one_is() -> None:
    samples = run_of("cam0", 10) + run_of("cam1", 20)
    result = many_summary(samples, ["cam0", "cam1"])
    assert result["all_proven_s"] == 20.0
    assert result["cameras"]["cam0"]["proven_s"] == 10.0
    never = many_summary(
        [*samples, Sample(0.0, "cam2", "learning", "teacher", None, 5, None, "")], ["cam0", "cam2"]
    )
    assert never["all_proven_s"] is None


def test_the_picture_has_a_row_per_camera(tmp_path: Path) -> None:
    one = cv2.imread(str(plot(run_of("cam0", 10), tmp_path / "one.png", title="office")))
    two = cv2.imread(str(plot(run_of("cam0", 10) + run_of("cam1", 20), tmp_path / "two.png", title="office")))
    assert one is not None and two is not None
    assert two.shape[0] > one.shape[0] * 1.5 and two.shape[1] == one.shape[1]


def test_a_run_drawn_again_from_its_samples_file_gives_the_same_figures(tmp_path: Path) -> None:
    samples = run_of("cam0", 10)
    path = tmp_path / "lifecycle-samples.json"
    path.write_text(json.dumps([asdict(s) for s in samples]))
    assert summary(load_samples(path)) == summary(samples)
    path.write_text('[{"t": 1}]')
    with pytest.raises(UsageError, match="not a lifecycle samples file"):
        load_samples(path)
