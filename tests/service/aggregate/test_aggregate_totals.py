"""Group totals: sums, staleness, repeats, overlaps (max and roi), and the config file's errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.aggregate.config import Group, load_aggregate_config
from service.aggregate.totals import Latest, group_total, parse_count
from service.cli import main
from service.errors import UsageError


def doc(cam: str, count: int, frame: int, ts: str = "2026-01-01T12:00:00.000Z") -> dict[str, object]:
    return {"v": 1, "camera": cam, "count": count, "smoothed": float(count), "timestamp": ts, "frame": frame}


def test_sum_of_fresh_cameras_and_stale_ones_listed() -> None:
    latest = Latest()
    latest.update(doc("a", 3, 1), now=100.0)
    latest.update(doc("b", 4, 1), now=100.0)
    group = Group(cameras=["a", "b", "c"])
    total = group_total("floor", group, latest.readings, now=101.0, stale_after_s=5)
    assert total["total"] == 7 and total["fresh"] == ["a", "b"] and total["stale"] == ["c"]
    assert total["complete"] is False
    latest.update(doc("a", 5, 2), now=104.0)
    total = group_total("floor", group, latest.readings, now=106.0, stale_after_s=5)
    assert total["total"] == 5 and total["stale"] == ["b", "c"]  # b is 6 s old
    cams = {c["camera"]: c for c in total["cameras"]}  # type: ignore[union-attr, index]
    assert cams["b"]["stale"] is True and cams["b"]["age_s"] == 6.0 and cams["c"]["count"] is None
    latest.update(doc("b", 1, 9), now=106.5)  # b comes back: it rejoins
    total = group_total("floor", group, latest.readings, now=107.0, stale_after_s=5)
    assert total["total"] == 6 and total["fresh"] == ["a", "b"]


def test_a_repeated_count_does_not_keep_a_dead_camera_fresh() -> None:
    latest = Latest()
    assert latest.update(doc("a", 3, 1), now=0.0)
    assert not latest.update(doc("a", 3, 1), now=9.0)  # a daemon re-publishing its latest count
    total = group_total("g", Group(cameras=["a"]), latest.readings, now=9.0, stale_after_s=5)
    assert total["stale"] == ["a"] and total["total"] == 0


def test_fully_overlapping_pair_counts_max_roi_pair_sums() -> None:
    latest = Latest()
    for cam, n in (("a", 2), ("b", 5), ("c", 3), ("d", 1), ("e", 4)):
        latest.update(doc(cam, n, 1), now=0.0)
    group = Group.model_validate(
        {
            "cameras": ["a", "b", "c", "d", "e"],
            "overlaps": [
                {"cameras": ["a", "b"], "combine": "max"},
                {"cameras": ["c", "d"], "combine": "roi"},
            ],
        }
    )
    total = group_total("g", group, latest.readings, now=1.0, stale_after_s=5)
    assert total["total"] == 5 + (3 + 1) + 4  # max(a, b) + (c + d) + e
    assert total["overlaps"] == [
        {"cameras": ["a", "b"], "combine": "max", "count": 5},
        {"cameras": ["c", "d"], "combine": "roi", "count": 4},
    ]
    latest.update(doc("b", 5, 2), now=0.0)  # b goes stale (older than 5 s at now=10), a is refreshed
    latest.update(doc("a", 2, 2), now=9.0)
    for cam in "cde":
        latest.update(doc(cam, 1, 3), now=9.0)
    total = group_total("g", group, latest.readings, now=10.0, stale_after_s=5)
    assert total["stale"] == ["b"] and total["total"] == 2 + 2 + 1  # max over the fresh member only


def test_malformed_count_documents_are_refused() -> None:
    for bad in ({"v": 2}, {**doc("a", 1, 1), "count": -1}, {**doc("a", 1, 1), "count": True}, [], "x"):
        with pytest.raises(ValueError):
            parse_count(bad)
    with pytest.raises(ValueError):
        parse_count({**doc("a", 1, 1), "timestamp": "yesterday"})


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "agg.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "where"),
    [
        (
            "groups:\n  f1:\n    cameras: [a, b]\n    overlaps:\n      - cameras: [a, z]\n",
            "agg.yaml:2:3: groups.f1: Value error, overlap camera 'z'",
        ),
        (
            "groups:\n  f1:\n    cameras: [a]\n    colour: red\n",
            "agg.yaml:4:5: groups.f1.colour: unknown key",
        ),
        ("zenoh:\n  key_prefix: 'a/*'\ngroups: {f: {cameras: [a]}}\n", "zenoh"),
        ("groups: {'bad name': {cameras: [a]}}\n", "groups"),
        ("stale_after_s: 0\ngroups: {f: {cameras: [a]}}\n", "agg.yaml:1:16: stale_after_s"),
        ("groups: {}\n", "groups"),
    ],
)
def test_config_errors_say_where(tmp_path: Path, text: str, where: str) -> None:
    with pytest.raises(UsageError) as err:
        load_aggregate_config(write(tmp_path, text))
    assert where in str(err.value), str(err.value)


def test_cli_bad_config_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, "groups:\n  f1:\n    cameras: [a, a]\n")
    assert main(["aggregate", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "agg.yaml" in err and "twice" in err
    ok = write(tmp_path, "groups: {f: {cameras: [a]}}\n")
    assert main(["aggregate", "--config", str(ok)]) == 2  # a client without a router endpoint
    assert "zenoh.connect" in capsys.readouterr().err
    assert (
        main(["aggregate", "--config", str(ok), "--zenoh-connect", "tcp/127.0.0.1:1", "--stale-after", "-1"])
        == 2
    )
