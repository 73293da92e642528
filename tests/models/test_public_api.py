"""The documented ``models`` names give the documented objects in any import order, and lazily.

Each order runs in a fresh interpreter: what a process imported first decides which attributes the
package has, so one process could not test more than one order.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

# Prints, for every public name, what ``models.<name>`` is after the given imports ran first.
CHECK = """
import importlib, inspect, json, sys, types
{first}
import models
report = {{}}
for name in models.__all__:
    value = getattr(models, name)
    home = importlib.import_module(models._exports()[name])
    report[name] = {{
        "module": isinstance(value, types.ModuleType),
        "kind": "class" if inspect.isclass(value) else "function" if callable(value) else type(value).__name__,
        "same": value is getattr(home, name),
    }}
print(json.dumps(report))
"""

ORDERS = {
    "from models import onms, rotated_iou": "from models import onms, rotated_iou",
    "every implementation module first": (
        "import models\nfor m in sorted(set(models._exports().values())): importlib.import_module(m)"
    ),
    "every implementation module first, reversed": (
        "import models\nfor m in sorted(set(models._exports().values()), reverse=True): "
        "importlib.import_module(m)"
    ),
    "the names first, then their modules": (
        "from models import *\nimport models.box_merge, models.loss, models.eval.protocol"
    ),
}


def _run(code: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.parametrize("first", list(ORDERS.values()), ids=list(ORDERS))
def test_public_names_are_the_documented_objects_in_any_import_order(first: str) -> None:
    report = json.loads(_run(CHECK.format(first=first)).strip().splitlines()[-1])
    assert not [name for name, r in report.items() if r["module"]], report
    assert all(r["same"] for r in report.values()), report
    assert report["onms"]["kind"] == report["rotated_iou"]["kind"] == "function"
    assert report["rotated_iou_pairs"]["kind"] == report["load_detector"]["kind"] == "function"
    assert report["Detector"]["kind"] == report["Letterbox"]["kind"] == "class"
    assert report["BOX_DIM"]["kind"] == "int"


def test_no_submodule_is_named_like_a_public_name() -> None:
    """A submodule ``models.X`` would become the attribute ``X`` once imported, hiding the export."""
    import pkgutil

    import models

    submodules = {m.name for m in pkgutil.iter_modules(models.__path__)}
    assert submodules, "no submodules found"
    assert not submodules & set(models.__all__)


def test_the_lazy_exports_stay_cheap() -> None:
    """``import models`` and ``occupancy --help`` import no torch, numpy or OpenCV."""
    out = _run(
        """
        import contextlib, io, sys
        import models
        from service.cli import main
        with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
            main(["--help"])
        print(sorted({m.split(".")[0] for m in sys.modules} & {"torch", "numpy", "cv2"}))
        """
    )
    assert out.strip().splitlines()[-1] == "[]"
