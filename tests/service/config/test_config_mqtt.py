"""The ``mqtt:`` section: defaults, ``occupancy config check`` refusing bad values at FILE:LINE:COL,
``occupancy serve --mqtt HOST:PORT``, and the password that is never printed."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.cli import main
from service.cli.serve import add_arguments, build_config
from service.config.load import apply_overrides, parse_config
from service.errors import UsageError

CAMERA = "cameras:\n  - id: lobby\n    source: lobby.mp4\n"


def test_off_by_default_and_sensible_when_on() -> None:
    config = parse_config(CAMERA)
    assert not config.mqtt.enabled and config.mqtt.discovery
    on = parse_config(CAMERA + "mqtt:\n  enabled: true\n  host: broker.local\n")
    assert on.mqtt.broker_url == "mqtt://broker.local:1883"
    assert (on.mqtt.base_topic, on.mqtt.discovery_prefix, on.mqtt.node, on.mqtt.client) == (
        "occupancy", "homeassistant", "occupancy", "occupancy"
    )  # fmt: skip
    tls = parse_config(CAMERA + "mqtt:\n  enabled: true\n  tls_ca_certs: /etc/ca.pem\n")
    assert tls.mqtt.uses_tls and tls.mqtt.broker_url == "mqtts://127.0.0.1:8883"
    site = parse_config(CAMERA + "mqtt:\n  base_topic: site/floor-2\n")
    assert site.mqtt.node == "site_floor-2"  # a second box on the broker gets its own devices


@pytest.mark.parametrize(
    ("section", "where", "message"),
    [
        ("  port: 0\n", "5:9: mqtt.port", "greater than or equal to 1"),
        ("  keepalive_s: 2\n", "5:16: mqtt.keepalive_s", "greater than or equal to 5"),
        ("  outbox: 0\n", "5:11: mqtt.outbox", "greater than or equal to 10"),
        ("  base_topic: site/#\n", "5:15: mqtt.base_topic", "no + or #"),
        ("  discovery_prefix: /ha\n", "5:21: mqtt.discovery_prefix", "no leading $ or /"),
        ("  node_id: my box\n", "5:12: mqtt.node_id", "should match pattern"),
        ("  tls_insecure: true\n", "5:17: mqtt.tls_insecure", "applies to TLS only"),
        ("  password_file: /run/secrets/mqtt\n", "5:18: mqtt.password_file", "needs username"),
        ("  tls: true\n  tls_client_cert: box.pem\n", "6:20: mqtt.tls_client_cert", "go together"),
        (
            "  reconnect_min_s: 10\n  reconnect_max_s: 5\n",
            "5:20: mqtt.reconnect_min_s",
            "at most reconnect_max_s",
        ),
        ("  hots: broker\n", "5:3: mqtt.hots", "unknown key"),
    ],
)
def test_config_check_refuses_a_bad_mqtt_section_at_its_place(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], section: str, where: str, message: str
) -> None:
    path = tmp_path / "daemon.yaml"
    path.write_text(CAMERA + "mqtt:\n" + section)
    assert main(["config", "check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"occupancy config: error: {path}:{where}: "), err
    assert message in err and "\n" not in err


def test_tls_insecure_is_taken_only_with_tls() -> None:
    config = parse_config(CAMERA + "mqtt:\n  tls: true\n  tls_insecure: true\n")
    assert config.mqtt.tls_insecure and config.mqtt.uses_tls


def test_the_password_is_never_printed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    secret = "Pw-7c1e-never-shown"
    password = tmp_path / "mqtt.password"
    password.write_text(secret + "\n")
    path = tmp_path / "daemon.yaml"
    path.write_text(CAMERA + f"mqtt:\n  enabled: true\n  username: occupancy\n  password_file: {password}\n")
    assert main(["config", "check", "--print", str(path)]) == 0
    printed = capsys.readouterr().out
    assert secret not in printed and f'"password_file": "{password}"' in printed
    assert main(["config", "check", str(path)]) == 0
    assert secret not in capsys.readouterr().out
    config = parse_config(path.read_text())
    for shown in (repr(config), str(config.model_dump()), config.model_dump_json()):
        assert secret not in shown


def test_serve_mqtt_flag_turns_it_on_at_host_and_port() -> None:
    import argparse

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--source", "a.mp4", "--mqtt", "broker.local:1884"])
    config = build_config(args)
    assert config.mqtt.enabled and (config.mqtt.host, config.mqtt.port) == ("broker.local", 1884)
    assert apply_overrides(parse_config(CAMERA), mqtt=":1883").mqtt.host == "127.0.0.1"
    with pytest.raises(UsageError, match="--mqtt"):
        apply_overrides(parse_config(CAMERA), mqtt="broker.local")
    with pytest.raises(UsageError, match=r"mqtt\.port"):
        apply_overrides(parse_config(CAMERA), mqtt="broker.local:0")
