"""Fixtures for this folder; helpers live in teacher_support.py (a unique name, importable from tests)."""

from teacher_support import *  # noqa: F403
