"""The YAML config: the example file is valid, errors name file:line:column, flags override the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.cli import main
from service.config.load import apply_overrides, load_config, parse_config
from service.config.model import DaemonConfig
from service.errors import UsageError

REPO = Path(__file__).resolve().parents[3]
EXAMPLE = REPO / "deploy" / "config.example.yaml"


def test_example_file_is_valid_and_documents_every_option() -> None:
    config = load_config(EXAMPLE)
    assert [c.id for c in config.cameras] == ["lobby", "meeting"]
    assert config.cameras[1].roi is not None and config.cameras[1].roi.type == "polygon"
    text = EXAMPLE.read_text()

    def fields(model: type) -> set[str]:
        names = set(model.model_fields)  # type: ignore[attr-defined]
        for info in model.model_fields.values():  # type: ignore[attr-defined]
            for sub in getattr(info.annotation, "__args__", (info.annotation,)):
                if isinstance(sub, type) and hasattr(sub, "model_fields"):
                    names |= fields(sub)
        return names

    from service.config.model import CameraConfig, CircleRoi, PolygonRoi

    every = fields(DaemonConfig) | fields(CameraConfig) | fields(CircleRoi) | fields(PolygonRoi)
    missing = sorted(name for name in every if f"{name}:" not in text)
    assert missing == []


def test_empty_file_gives_defaults() -> None:
    config = parse_config("", "empty.yaml")
    assert config.cameras == [] and config.http.port == 8080


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "cameras:\n  - id: a\n    source: x.mp4\n    fps: -3\n",
            "f.yaml:4:10: cameras[0].fps: Input should be greater than 0",
        ),
        ("cameras:\n  - id: a\n    sourc: x\n", "f.yaml:3:5: cameras[0].sourc: unknown key"),
        ("cameras:\n  - id: a\n", "f.yaml:2:5: cameras[0].source: required key is missing"),
        ("video:\n  bogus: 1\n", "f.yaml:2:3: video.bogus: unknown key"),
        (
            "cameras:\n  - id: a\n    source: y\n    roi:\n      type: circle\n      cx: 1\n      cy: 2\n      r: -5\n",
            "f.yaml:8:10: cameras[0].roi.r: Input should be greater than 0",
        ),
        (
            "model:\n  input_size: 100\n",
            "f.yaml:2:15: model.input_size: Value error, must be a multiple of 32",
        ),
        (
            "model:\n  detector: teacher\ncameras:\n  - id: a\n    source: y\n    adaptation: {enabled: true}\n",
            "f.yaml:6:27: cameras[0].adaptation.enabled: adaptation fine-tunes SARM weights",
        ),
        (
            "cameras:\n  - id: a\n    source: y\n    adaptation:\n      frames: 2\n",
            "f.yaml:5:15: cameras[0].adaptation.frames: Input should be greater than or equal to 4",
        ),
        (
            "model:\n  auto:\n    min_agreement: 1.5\n",
            "f.yaml:3:20: model.auto.min_agreement: Input should be less than or equal to 1",
        ),
        (
            "model:\n  auto:\n    min_agreement: 0\n",
            "f.yaml:3:20: model.auto.min_agreement: Input should be greater than 0",
        ),
        (
            "model:\n  auto:\n    audit_interval_s: -5\n",
            "f.yaml:3:23: model.auto.audit_interval_s: Input should be greater than 0",
        ),
        (
            "model:\n  detector: automatic\n",
            "f.yaml:2:13: model.detector: Input should be 'auto', 'sarm' or 'teacher'",
        ),
        (
            "cameras:\n  - id: a\n    source: y\n    adaptation:\n      retry_min_s: 60\n      retry_max_s: 10\n",
            "f.yaml:4:5: cameras[0].adaptation: Value error, retry_max_s must be at least retry_min_s",
        ),
        ("x: [\n", "f.yaml:2:1: invalid YAML"),
        ("- 1\n", "f.yaml:1:1: the file must be a mapping"),
    ],
)
def test_errors_name_their_place(text: str, expected: str) -> None:
    with pytest.raises(UsageError) as err:
        parse_config(text, "f.yaml")
    assert str(err.value).startswith(expected)
    assert "\n" not in str(err.value)


def test_flags_override_the_file(tmp_path: Path) -> None:
    config = load_config(EXAMPLE)
    out = apply_overrides(
        config,
        sources=["a.mp4", "rtsp://u:p@h/s"],
        loop=True,
        http="0.0.0.0:9000",
        zenoh_listen=["tcp/127.0.0.1:7447"],
        data_dir=tmp_path,
    )
    assert [(c.id, c.source, c.loop) for c in out.cameras] == [
        ("cam0", "a.mp4", True),
        ("cam1", "rtsp://u:p@h/s", True),
    ]
    assert (out.http.host, out.http.port) == ("0.0.0.0", 9000)
    assert out.zenoh.listen == ["tcp/127.0.0.1:7447"] and out.zenoh.connect == config.zenoh.connect
    assert out.data_dir == tmp_path
    assert config.cameras[0].id == "lobby"  # the original is untouched
    with pytest.raises(UsageError, match="HOST:PORT"):
        apply_overrides(config, http="nonsense")


def test_config_check_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out
    assert "2 camera(s)" in out and "secret" not in out  # the example's RTSP password is not printed
    bad = tmp_path / "bad.yaml"
    bad.write_text("cameras:\n  - id: a\n    source: x\n    fps: 0\n")
    assert main(["config", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"occupancy config: error: {bad}:4:10: cameras[0].fps: Input should be greater than 0"
    assert main(["config", "check", str(tmp_path / "absent.yaml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_the_token_is_a_secret_that_is_never_printed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    token = "tok-3f9a7c1e-never-shown"
    path = tmp_path / "daemon.yaml"
    path.write_text(f"cameras:\n  - id: a\n    source: x.mp4\nhttp:\n  token: {token}\n")
    assert main(["config", "check", "--print", str(path)]) == 0
    printed = capsys.readouterr().out
    assert token not in printed and "tok-" not in printed
    assert '"token": "**********"' in printed  # says a token is set, not which
    assert main(["config", "check", str(path)]) == 0
    assert token not in capsys.readouterr().out

    config = load_config(path)
    assert config.http.token is not None and config.http.token.get_secret_value() == token  # still usable
    for shown in (
        repr(config),
        str(config),
        repr(config.http),
        str(config.model_dump()),
        config.model_dump_json(),
    ):
        assert token not in shown
    # the flags keep it (apply_overrides dumps and re-validates the config)
    out = apply_overrides(config, http="127.0.0.1:9000")
    assert out.http.token is not None and out.http.token.get_secret_value() == token
    # an empty token is no token (as an empty OCCUPANCY_TOKEN is)
    assert parse_config("http: {token: ''}\n").http.token is None
