"""Weights that change under a running daemon: reload them without a restart and without a video gap.

``WeightsWatcher`` polls the weights files the daemon runs (``model.weights`` and each camera's
``weights``) and, when one changed and has stopped changing (same size and time on two looks in a
row, so a file being copied in is not read half-written), loads a new detector from it on its own
thread and hands it to ``swap``; the detection worker takes it between two passes. ``reload()``
(SIGHUP) reloads them all at once. A file that does not load (corrupt, wrong variant) is logged and
counted, and the running detector stays; the daemon's ``load`` (``service.known_good``) also puts it in
health until a file that loads returns.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

Stamp = tuple[int, int] | None


def _stamp(path: Path) -> Stamp:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)


class WeightsWatcher:
    """Reload detectors whose weights file changed.

    Args:
        files: detector key (``""`` the daemon's, else a camera id) -> weights file.
        load: ``load(key, path) -> detector``; may raise (the old detector then stays).
        swap: ``swap(key, detector)``, from this watcher's thread.
        interval_s: seconds between looks at the files.
    """

    def __init__(
        self,
        files: dict[str, Path],
        load: Callable[[str, Path], Any],
        swap: Callable[[str, Any], None],
        *,
        interval_s: float = 2.0,
    ) -> None:
        self.files, self.load, self.swap, self.interval_s = dict(files), load, swap, interval_s
        self._seen: dict[str, Stamp] = {key: _stamp(path) for key, path in self.files.items()}
        self._pending: dict[str, Stamp] = {}
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._force = False
        self._thread = threading.Thread(target=self._run, name="weights-watch", daemon=True)
        self.reloads = 0
        self.failures = 0
        self.last_error: str | None = None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)

    def reload(self) -> None:
        """Reload every watched file now (SIGHUP); safe to call from a signal handler."""
        self._force = True
        self._wake.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.interval_s)
            self._wake.clear()
            if self._stop.is_set():
                return
            force, self._force = self._force, False
            for key, path in self.files.items():
                stamp = _stamp(path)
                if force:
                    self._reload(key, path, stamp, why="SIGHUP")
                elif stamp != self._seen[key] and stamp is not None:
                    if self._pending.get(key) == stamp:  # unchanged since the last look: complete
                        self._reload(key, path, stamp, why="the file changed")
                    else:
                        self._pending[key] = stamp

    def _reload(self, key: str, path: Path, stamp: Stamp, *, why: str) -> None:
        self._pending.pop(key, None)
        self._seen[key] = stamp
        who = f"camera {key}" if key else "the daemon"
        try:
            detector = self.load(key, path)
        except Exception as err:
            self.failures += 1
            self.last_error = f"{path}: {' '.join(str(err).split())[:200]}"
            log.error(
                "reloading %s's weights (%s) failed, keeping the running ones: %s", who, why, self.last_error
            )
            return
        self.swap(key, detector)
        self.reloads += 1
        log.warning("reloaded %s's weights from %s (%s)", who, path, why)
