"""The daemon's one root error, and the few kinds the CLI tells apart."""

from __future__ import annotations


class OccupancyError(Exception):
    """Root of every error the daemon raises on purpose."""


class UsageError(OccupancyError):
    """Bad usage or bad input (a flag, a config file, a path): the CLI exits 2 with this one line."""


class SourceError(OccupancyError):
    """A camera or file cannot be opened or read; the source reconnects, the daemon carries on."""


class StoreError(OccupancyError):
    """The history database cannot be written (disk full, read-only); the daemon runs degraded."""
