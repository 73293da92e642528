"""Fixtures for this folder; helpers live in api_support.py (a unique name, importable from tests)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))  # polling, daemon_media

from api_support import *  # noqa: F403
