"""Marks every test ``unit`` or ``integration``, and ``browser`` (an integration test) by what it runs.

A test is ``integration`` when it starts a live part, runs a whole command or is ``slow``: it lives
in ``tests/integration/`` or ``tests/clients/``, carries the ``rtsp``, ``browser`` or ``slow`` marker,
uses a fixture that starts a server, a daemon or a broker (:data:`LIVE_FIXTURES`), or its module
imports something in :data:`LIVE_PARTS` (a real uvicorn, a Zenoh session, a child process,
mosquitto, an RTSP camera, Chromium, the daemon, an ``occupancy`` command, the teacher network). It
is ``browser`` when it drives headless Chromium. Every other test is ``unit``: ``pytest -m unit`` is
the quick run (docs/INSTALL.md, "Commands"). A module decides for itself with
``pytestmark = pytest.mark.unit`` (or ``integration``).
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
LIVE_FOLDERS = (TESTS / "integration", TESTS / "clients")
BROWSER_FIXTURES = frozenset({"browser", "chromium", "new_page"})
LIVE_FIXTURES = frozenset(
    {"live", "serve", "hls_serve", "daemon", "module_daemon", "daemons", "zenoh_daemon", "router", "broker"}
)
LIVE_PARTS = (
    "zenoh",
    "subprocess",
    "uvicorn",
    "websockets",
    "paho",
    "playwright",
    "http.server",
    "children",  # the tests/support helpers that start a child process, a broker, a camera, Chromium
    "mosquitto",
    "rtsp_camera",
    "chromium",
    "zenoh_support",
    "service.app.Daemon",
    "service.api.server",
    "service.publishers.zenoh",
    "service.publishers.mqtt",
    "service.aggregate.service",
    "service.cli.main",  # a whole command: decode, detect, label, train, write, read back
    "models.teacher.load_teacher",  # the teacher network on whole frames
    "models.teacher.FisheyeTeacher",
    "models.teacher.measure",
)
"""Modules (or ``module.name``) whose import makes a test module ``integration``."""


@functools.cache
def imported(path: Path) -> frozenset[str]:
    """What the file at ``path`` imports, at its top level or inside a function: each module, and
    each ``module.name`` of a ``from module import name``."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return frozenset(names)


def uses_live_part(path: Path) -> bool:
    """Whether the test module at ``path`` imports a live part (see :data:`LIVE_PARTS`)."""
    return any(name == part or name.startswith(part + ".") for name in imported(path) for part in LIVE_PARTS)


def kind_of(item: pytest.Item) -> str:
    """``browser``, ``integration`` or ``unit`` for ``item`` (see the module docstring)."""
    fixtures = set(getattr(item, "fixturenames", ()))
    if item.get_closest_marker("browser") or fixtures & BROWSER_FIXTURES:
        return "browser"
    for chosen in ("integration", "unit"):
        if item.get_closest_marker(chosen):
            return chosen
    path = Path(str(item.path)).resolve()
    if (
        any(path.is_relative_to(folder) for folder in LIVE_FOLDERS)
        or item.get_closest_marker("rtsp")
        or item.get_closest_marker("slow")
        or fixtures & LIVE_FIXTURES
        or uses_live_part(path)
    ):
        return "integration"
    return "unit"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Add the ``unit``, ``integration`` or ``browser`` (+ ``integration``) marker to each test."""
    for item in items:
        kind = kind_of(item)
        if kind == "browser":
            item.add_marker(pytest.mark.browser)
            item.add_marker(pytest.mark.integration)
        elif not item.get_closest_marker(kind):
            item.add_marker(getattr(pytest.mark, kind))
