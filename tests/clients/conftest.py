"""Fixtures for this folder; helpers live in clients_support.py (a unique name, importable from tests)."""

from clients_support import *  # noqa: F403
