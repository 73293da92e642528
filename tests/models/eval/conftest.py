"""Fixtures for this folder; helpers live in eval_support.py (a unique name, importable from tests)."""

from eval_support import *  # noqa: F403
