"""Fixtures for this folder; helpers live in net_support.py (a unique name, importable from tests)."""

from net_support import *  # noqa: F403
