"""The ``hls:`` and ``rtsp:`` config sections and ``occupancy serve --rtsp HOST:PORT``."""

from __future__ import annotations

import argparse

import pytest
from pydantic import ValidationError

from service.cli import serve
from service.config.model import DaemonConfig
from service.errors import UsageError


def parse(*argv: str) -> DaemonConfig:
    parser = argparse.ArgumentParser()
    serve.add_arguments(parser)
    return serve.build_config(parser.parse_args(["--source", "clip.mp4", *argv]))


def test_defaults_hls_on_rtsp_off_on_port_8554_of_the_http_host() -> None:
    config = parse()
    assert config.hls.enabled and config.hls.segment_s == 1.0 and config.hls.playlist_segments == 6
    assert config.hls.part_s == 0.2
    assert not config.rtsp.enabled and config.rtsp.port == 8554 and config.rtsp.host is None


@pytest.mark.parametrize(
    ("flag", "host", "port"),
    [(":8554", None, 8554), ("0.0.0.0:9554", "0.0.0.0", 9554), ("[::1]:0", "::1", 0)],
)
def test_rtsp_flag_turns_rtsp_on_there(flag: str, host: str | None, port: int) -> None:
    config = parse("--rtsp", flag, "--http", "127.0.0.2:8080")
    assert config.rtsp.enabled and config.rtsp.host == host and config.rtsp.port == port
    assert config.http.host == "127.0.0.2"


def test_rtsp_flag_with_a_bad_port_is_a_usage_error_naming_the_flag() -> None:
    with pytest.raises(UsageError, match="--rtsp"):
        parse("--rtsp", "host:99999")


@pytest.mark.parametrize(
    "section",
    [
        {"hls": {"segment_s": 0}},
        {"hls": {"playlist_segments": 1}},
        {"hls": {"partial": True}},
        {"hls": {"segment_s": 0.5, "part_s": 0.6}},
        {"rtsp": {"port": 70000}},
        {"rtsp": {"user": "a:b"}},
        {"rtsp": {"enabled": True, "extra": 1}},
    ],
)
def test_bad_sections_are_refused(section: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        DaemonConfig.model_validate(section)
