import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))

from real_data import real_dir  # noqa: F401 - a fixture
