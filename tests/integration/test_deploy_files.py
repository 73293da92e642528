"""The deploy files, checked by every means that runs here (no Docker engine, no systemd as init).

- Dockerfile: parsed instruction by instruction (valid keywords, a non-root USER, HEALTHCHECK,
  exec-form ENTRYPOINT/CMD, COPY sources that exist, the torch pin); its ENTRYPOINT+CMD is started
  outside a container and its HEALTHCHECK command is run against it.
- compose.yaml: parsed with yaml (router service, the daemon as a client of it, volumes); the files
  it mounts validate with the daemon's and the aggregator's own loaders.
- occupancy.service: ``systemd-analyze verify`` and ``security --offline``, plus the properties asked.
"""

from __future__ import annotations

import configparser
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from service.aggregate.config import load_aggregate_config
from service.cli import build_parser as cli_parser
from service.config.load import load_config

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
sys.path.insert(0, str(REPO / "tests" / "support"))
import daemon_media as dm  # noqa: E402

INSTRUCTIONS = {
    "FROM", "RUN", "CMD", "LABEL", "EXPOSE", "ENV", "ADD", "COPY", "ENTRYPOINT", "VOLUME", "USER",
    "WORKDIR", "ARG", "ONBUILD", "STOPSIGNAL", "HEALTHCHECK", "SHELL",
}  # fmt: skip


def parse_cli(argv: list[str]) -> None:
    """The ``occupancy`` CLI accepts ``argv`` (its parser exits 2 otherwise)."""
    args = cli_parser(argv).parse_args(argv)
    assert args.command == argv[0]


def dockerfile() -> list[tuple[str, str]]:
    """``[(INSTRUCTION, arguments)]`` with comments dropped and ``\\`` continuations joined."""
    out: list[tuple[str, str]] = []
    pending = ""
    for raw in (DEPLOY / "Dockerfile").read_text().splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if line.startswith("#"):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        text = pending + line
        pending = ""
        word, _, args = text.partition(" ")
        out.append((word, args.strip()))
    assert not pending, "a continuation line runs off the end"
    return out


def exec_form(args: str) -> list[str]:
    value = json.loads(args)
    assert isinstance(value, list) and all(isinstance(v, str) for v in value), args
    return value


def test_dockerfile_instructions_user_healthcheck_and_pins() -> None:
    steps = dockerfile()
    words = [w for w, _ in steps]
    assert set(words) <= INSTRUCTIONS, set(words) - INSTRUCTIONS
    assert all(w.isupper() for w in words)
    assert steps[0] == ("FROM", "python:3.11-slim")
    users = [a for w, a in steps if w == "USER"]
    assert users and users[-1].split(":")[0] not in ("0", "root"), "the image must run as a non-root user"
    assert words.index("USER") < words.index("CMD") and words.count("HEALTHCHECK") == 1
    health = next(a for w, a in steps if w == "HEALTHCHECK")
    assert "--start-period=" in health and "CMD [" in health
    health_cmd = exec_form(health[health.index("CMD ") + 4 :])
    assert health_cmd[:2] == ["python", "-c"] and "/api/v1/health" in health_cmd[2]
    assert "urllib.request" in health_cmd[2] and "curl" not in health
    runs = " ".join(a for w, a in steps if w == "RUN")
    assert f"{LOCK_TORCH} --index-url https://download.pytorch.org/whl/cpu" in runs, (
        "the image's torch must be the lock's (the CPU build)"
    )
    assert "pip install -c requirements/lock.txt ." in runs, "the image installs the locked releases"
    for word, args in steps:
        if word == "COPY":
            *sources, _dest = args.split()
            for src in sources:
                assert (REPO / src).exists(), f"COPY {src}: not in the build context"
    entry, cmd = exec_form(dict(steps)["ENTRYPOINT"]), exec_form(dict(steps)["CMD"])
    assert entry == ["occupancy"]
    parse_cli(cmd)  # the command line the CLI accepts (exits 2 otherwise)
    assert "useradd" in runs and "--uid 10001" in runs


LOCK_TORCH = "\"$(grep -m1 '^torch==' requirements/lock.txt)\""
"""How the Dockerfile and the Makefile read torch's version: the lock's ``torch==`` line."""


def test_one_place_for_the_torch_version() -> None:
    """requirements/lock.txt names torch once; the Makefile reads it there; pyproject's range admits it."""
    from packaging.specifiers import SpecifierSet

    lock = (REPO / "requirements" / "lock.txt").read_text()
    locked = re.findall(r"^torch==([0-9][^\s;+]*)$", lock, re.M)
    assert len(locked) == 1, "requirements/lock.txt must have one torch== line (no local label)"
    makefile = (REPO / "Makefile").read_text()
    assert "TORCH_VERSION := $(shell sed -n 's/^torch==" in makefile and "torch==$(TORCH_VERSION)" in makefile
    assert not re.search(r"torch==[0-9]", makefile + (DEPLOY / "Dockerfile").read_text())
    pyproject = (REPO / "pyproject.toml").read_text()
    spec = re.search(r'^\s*"torch([<>=!~][^"]*)"', pyproject, re.M)
    assert spec and locked[0] in SpecifierSet(spec.group(1)), "pyproject's torch range must admit the lock's"


def health_check_command(port: int) -> list[str]:
    steps = dict(dockerfile())
    health = steps["HEALTHCHECK"]
    command = exec_form(health[health.index("CMD ") + 4 :])
    return [sys.executable, command[1], command[2].replace("127.0.0.1:8080", f"127.0.0.1:{port}")]


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_the_images_command_runs_outside_a_container_and_passes_its_healthcheck(tmp_path: Path) -> None:
    """ENTRYPOINT+CMD with the container's paths mapped to a temp dir and the port to a free loopback one."""
    steps = dict(dockerfile())
    argv = exec_form(steps["ENTRYPOINT"]) + exec_form(steps["CMD"])
    weights = dm.make_tiny_weights(tmp_path / "tiny.pt")
    clip = dm.make_clip(tmp_path / "clip.mp4", frames=15)
    config = tmp_path / "etc" / "config.yaml"
    config.parent.mkdir()
    config.write_text(
        yaml.safe_dump(
            {
                "cameras": [{"id": "lobby", "source": str(clip), "loop": True}],
                "model": {"detector": "sarm", "weights": str(weights), "detect_hz": 2, "threads": 1},
                "zenoh": {"enabled": False},
            }
        )
    )
    mapping = {"/etc/occupancy/config.yaml": str(config), "/var/lib/occupancy": str(tmp_path / "data")}
    port = dm.free_port()
    args = [mapping.get(a, a) for a in argv]
    args[args.index("--http") + 1] = f"127.0.0.1:{port}"  # loopback only in tests
    args[0] = str(Path(sys.executable).parent / args[0])  # the console script the image installs
    assert (
        health_check_command(port)[0]
        and subprocess.run(health_check_command(port), capture_output=True).returncode != 0
    )
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith(f"serving http://127.0.0.1:{port}/"), (
            line,
            proc.stderr.read() if proc.poll() else "",
        )
        check = subprocess.run(health_check_command(port), capture_output=True, text=True, timeout=10)
        assert check.returncode == 0, check.stderr
        assert (tmp_path / "data").is_dir(), "the data dir of the CMD is where history goes"
    finally:
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(10)
    assert code == 0


def test_compose_router_client_daemon_and_volumes() -> None:
    compose = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    services = compose["services"]
    router = services["zenoh-router"]
    assert router["image"].startswith("eclipse/zenoh:")
    assert "tcp/[::]:7447" in router["command"] and "7447:7447/tcp" in router["ports"]
    daemon = services["occupancy"]
    assert daemon["build"] == {"context": "..", "dockerfile": "deploy/Dockerfile"}
    assert "zenoh-router" in daemon["depends_on"]
    image_cmd = exec_form(dict(dockerfile())["CMD"])
    assert daemon["command"] == [*image_cmd, "--zenoh-connect", "tcp/zenoh-router:7447"]
    parse_cli(daemon["command"])
    mounts = {v.split(":")[1]: v for v in daemon["volumes"]}
    assert mounts["/etc/occupancy/config.yaml"].endswith(":ro")
    assert mounts["/var/lib/occupancy"].split(":")[0] in compose["volumes"], "the data dir is a named volume"
    host_config = DEPLOY / mounts["/etc/occupancy/config.yaml"].split(":")[0]
    config = load_config(host_config)  # the daemon's own validation
    assert config.zenoh.mode == "client" and config.zenoh.connect == ["tcp/zenoh-router:7447"]
    assert config.http.host == "0.0.0.0" and config.http.port == 8080
    assert "8080:8080" in daemon["ports"]
    aggregate = services["aggregate"]
    assert aggregate["profiles"] == ["aggregate"]
    parse_cli(aggregate["command"])
    agg_file = DEPLOY / aggregate["volumes"][0].split(":")[0]
    assert load_aggregate_config(agg_file).groups


def test_aggregate_example_validates_and_states_how_overlaps_combine() -> None:
    config = load_aggregate_config(DEPLOY / "aggregate.example.yaml")
    assert any(o.combine == "max" for g in config.groups.values() for o in g.overlaps)
    assert "lower bound" in (DEPLOY / "aggregate.example.yaml").read_text()


def unit() -> configparser.ConfigParser:
    parser = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    parser.optionxform = str  # type: ignore[assignment, method-assign]
    parser.read(DEPLOY / "occupancy.service")
    return parser


def test_systemd_unit_restarts_watches_and_sandboxes() -> None:
    service = unit()["Service"]
    assert service["Type"] == "notify" and service["Restart"] == "on-failure"
    assert service["WatchdogSec"].rstrip("s").isdigit()
    assert service["DynamicUser"] == "yes" or service.get("User") not in (None, "root")
    assert service["ProtectSystem"] == "strict" and service["NoNewPrivileges"] == "yes"
    exec_start = shlex.split(service["ExecStart"])
    data_dir = exec_start[exec_start.index("--data-dir") + 1]
    assert service["ReadWritePaths"].split() == [data_dir]
    assert f"/var/lib/{service['StateDirectory']}" == data_dir
    assert Path(exec_start[0]).name == "occupancy"
    parse_cli(exec_start[1:])


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_and_security(tmp_path: Path) -> None:
    text = (DEPLOY / "occupancy.service").read_text()
    console = Path(sys.executable).parent / "occupancy"
    copy = tmp_path / "occupancy.service"  # verify needs ExecStart to exist: point it at this venv's
    copy.write_text(text.replace("/opt/occupancy/venv/bin/occupancy", str(console)))
    env = {**os.environ, "SYSTEMD_LOG_LEVEL": "notice"}
    verify = subprocess.run(["systemd-analyze", "verify", str(copy)], capture_output=True, text=True, env=env)
    problems = [line for line in verify.stderr.splitlines() if "occupancy.service" in line]
    assert verify.returncode == 0 and not problems, verify.stderr
    security = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", str(copy)], capture_output=True, text=True, env=env
    )
    match = re.search(r"Overall exposure level for occupancy.service: ([\d.]+)", security.stdout)
    assert match, security.stdout[-500:] + security.stderr
    assert float(match.group(1)) <= 3.0, "sandboxing weaker than expected"
