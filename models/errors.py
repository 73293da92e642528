"""Errors raised by the detector library. The ``occupancy`` CLI turns any ``ModelsError`` into exit code 2."""

from __future__ import annotations


class ModelsError(Exception):
    """Root of every error this library raises on purpose."""


class DataError(ModelsError, ValueError):
    """A file or input that cannot be used: names the file, the item and what is wrong.

    ``str(err)`` is one line, for example
    ``gt.json: annotations[3].bbox: expected 5 numbers [cx, cy, w, h, deg], got 4``.
    """

    def __init__(self, source: str, item: str, problem: str) -> None:
        self.source, self.item, self.problem = source, item, problem
        where = f"{source}: {item}" if item else source
        super().__init__(f"{where}: {problem}")


class WeightsError(ModelsError, ValueError):
    """A weights file that is corrupt, of another variant, or otherwise unusable."""


class UsageError(ModelsError, ValueError):
    """Bad usage of a model tool (``occupancy train``, ``bench detector``...): a flag or a path.

    The ``occupancy`` CLI prints it as one line and exits 2, as it does the daemon's own ``UsageError``.
    """
