"""Fixtures for this folder; helpers live in zenoh_support.py (a unique name, importable from tests)."""

from zenoh_support import *  # noqa: F403
