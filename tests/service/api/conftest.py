"""Fixtures for this folder; helpers live in api_support.py (a unique name, importable from tests)."""

from api_support import *  # noqa: F403
