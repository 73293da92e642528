"""The layering rules of DESIGN.md, checked on the source tree (and the checker checked on a violation)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# (package whose modules are checked, packages it must never import)
RULES: list[tuple[str, tuple[str, ...]]] = [
    ("models", ("service", "clients")),
    ("clients", ("service",)),
    ("service.pipeline", ("service.api", "service.publishers")),
    ("service.api", ("service.pipeline", "service.sources")),
]


def imported_modules(path: Path) -> set[str]:
    """Absolute module names a Python file imports (``import a.b`` and ``from a.b import c``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def violations(root: Path, package: str, forbidden: tuple[str, ...]) -> list[str]:
    folder = root.joinpath(*package.split("."))
    bad: list[str] = []
    for path in sorted(folder.rglob("*.py")) if folder.is_dir() else []:
        for module in sorted(imported_modules(path)):
            if any(module == f or module.startswith(f + ".") for f in forbidden):
                bad.append(f"{path.relative_to(root)} imports {module}")
    return bad


@pytest.mark.parametrize(("package", "forbidden"), RULES)
def test_layering_rule_holds(package: str, forbidden: tuple[str, ...]) -> None:
    assert violations(ROOT, package, forbidden) == []


def test_checker_catches_models_importing_service(tmp_path: Path) -> None:
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "bad.py").write_text("from service.hub import Hub\nimport service.types as t\n")
    found = violations(tmp_path, "models", ("service", "clients"))
    assert found == [
        "models/bad.py imports service.hub",
        "models/bad.py imports service.hub.Hub",
        "models/bad.py imports service.types",
    ]


def test_import_linter_contracts_pass() -> None:
    """import-linter also sees imports made inside functions and through re-exports."""
    lint_imports = Path(sys.executable).with_name("lint-imports")
    result = subprocess.run([str(lint_imports)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
