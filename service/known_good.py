"""Weights files that stop loading: health says so, and a start runs on their last known good copy.

Every configured weights file that loads (at start, and on each reload by ``service.reload``) is kept
in ``service.weights_store``. While a configured file does not load, ``degraded[part(key)]`` names the
file and the reason (``/api/v1/health``, ``occupancy_degraded`` and ``occupancy_weights_failing`` in
``/metrics``) and a file that loads again clears it. A start whose file does not load runs on the
file's last good copy, degraded, instead of exiting; with no good copy it raises ``WeightsError`` (the
CLI exits 2 with the reason).

A detector key is ``""`` for the ``model`` section's detector, else a camera id (as in
``service.reload``).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, MutableMapping
from pathlib import Path
from typing import Any, Protocol

from models.errors import WeightsError
from service.config.model import DaemonConfig
from service.weights_store import GoodCopy, Stamp, WeightsStore, file_stamp

log = logging.getLogger(__name__)

PART = "weights"
"""``degraded`` key of the model section's weights; a camera's own are ``weights:<camera>``."""
LOADED_BEFORE = "the weights it loaded before"


class LoadConfigured(Protocol):
    """``service.app.load_configured_detector``: the model section's detector, or with ``weights`` a
    camera's own file at its own variant and size."""

    def __call__(self, config: DaemonConfig, weights: Path | None = None) -> Any: ...


def part(key: str) -> str:
    """The ``degraded`` key of detector ``key``'s weights: ``weights`` or ``weights:<camera>``."""
    return f"{PART}:{key}" if key else PART


def failing_weights(degraded: Mapping[str, str]) -> list[str]:
    """The detectors whose configured weights do not load now: ``model`` or camera ids, sorted."""
    return sorted(
        "model" if name == PART else name.removeprefix(f"{PART}:")
        for name in degraded
        if name == PART or name.startswith(f"{PART}:")
    )


def _one_line(err: BaseException, path: Path) -> str:
    text = " ".join(str(err).split())[:300] or type(err).__name__
    return text if str(path) in text else f"{path}: {text}"


class KnownGoodWeights:
    """Load the daemon's detectors through the last-good-copy store, reporting into ``degraded``.

    Args:
        config: the daemon's configuration (``data_dir``, the ``model`` section).
        load: ``load_configured_detector``.
        degraded: ``hub.degraded``.
    """

    def __init__(
        self, config: DaemonConfig, load: LoadConfigured, degraded: MutableMapping[str, str]
    ) -> None:
        self.config, self._load, self.degraded = config, load, degraded
        self.store = WeightsStore(config.data_dir)
        self._running: dict[str, str] = {}
        """Detector key -> what it runs, for the reason shown while its file does not load."""

    def model_detector(self, path: Path) -> Any:
        """The ``model`` section's detector (``path``: its weights file; unused for the teacher)."""
        if self.config.model.detector == "teacher":
            return self._load(self.config)
        return self.start("", path)

    def start(self, key: str, path: Path) -> Any:
        """Detector ``key`` from ``path`` at start; from its last good copy (degraded) when ``path``
        does not load. Raises ``WeightsError`` (the file's reason) when there is no good copy."""
        stamp = file_stamp(path)
        try:
            detector = self._from(key, path)
        except WeightsError as err:
            return self._fall_back(key, path, err)
        self._loaded(key, path, stamp)
        return detector

    def reload(self, key: str, path: Path) -> Any:
        """Detector ``key`` from ``path`` again (``service.reload``'s load callback): on failure
        ``degraded`` says why and the error is raised (the running detector stays)."""
        stamp = file_stamp(path)
        try:
            detector = self._from(key, path)
        except Exception as err:
            running = self._running.get(key, LOADED_BEFORE)
            self.degraded[part(key)] = f"{_one_line(err, path)}; running {running}"
            raise
        self._loaded(key, path, stamp)
        return detector

    def _from(self, key: str, path: Path) -> Any:
        if key:  # a camera's own file, at its own variant and size
            return self._load(self.config, path)
        model = self.config.model.model_copy(update={"weights": path})
        return self._load(self.config.model_copy(update={"model": model}))

    def _loaded(self, key: str, path: Path, stamp: Stamp | None) -> None:
        self.store.keep(path, stamp)
        self._running[key] = LOADED_BEFORE
        if self.degraded.pop(part(key), None) is not None:
            log.warning("%s loads again", path)

    def _fall_back(self, key: str, path: Path, err: WeightsError) -> Any:
        copy = self.store.copy_of(path)
        if copy is None:
            raise WeightsError(f"{err} (and no last good copy of it in {self.store.folder})") from None
        try:
            detector = self._from(key, copy.path)
        except WeightsError as copy_err:
            raise WeightsError(f"{err} (its last good copy does not load either: {copy_err})") from None
        self._running[key] = _described(copy)
        self.degraded[part(key)] = f"{_one_line(err, path)}; running {self._running[key]}"
        log.error("%s does not load, running %s: %s", path, self._running[key], err)
        return detector


def _described(copy: GoodCopy) -> str:
    return f"its last good copy from {copy.saved} ({copy.path})"
