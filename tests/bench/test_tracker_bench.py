"""``occupancy bench tracker`` runs through the CLI registry and reports its figures (no timing asserted)."""

from __future__ import annotations

import json

import pytest

from service.cli import main


def test_tracker_bench_reports_json(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["bench", "tracker", "--people", "20", "--frames", "30", "--runs", "1", "--size", "1024", "--json"]
    assert main(args) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["people"] == 20 and doc["frames"] == 30
    assert doc["tracker_ms_per_frame"] > 0 and doc["line_and_zone_ms_per_frame"] > 0
    # steady walkers with 5% dropped boxes and low-score false boxes: about one id per person
    assert 20 <= doc["track_ids_issued"] <= 24
    # the appearance cue: descriptors from painted frames, a second tracker given them
    assert doc["descriptors_ms_per_frame"] > 0 and doc["descriptor_us_per_box"] > 0
    assert doc["tracker_appearance_ms_per_frame"] > 0
    assert 20 <= doc["track_ids_issued_appearance"] <= 24


def test_tracker_bench_motion_only(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["bench", "tracker", "--people", "5", "--frames", "5", "--runs", "1", "--size", "512"]
    assert main([*args, "--no-appearance", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "descriptors_ms_per_frame" not in doc
