"""Fixtures for this folder; helpers live in train_support.py (a unique name, importable from tests)."""

from train_support import *  # noqa: F403
