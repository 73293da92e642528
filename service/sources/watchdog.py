"""One thread that notices stalled cameras while their readers are blocked inside FFmpeg."""

from __future__ import annotations

import threading
from collections.abc import Sequence

from service.sources.reader import SourceReader


class StallWatchdog:
    """Calls ``reader.check_stall()`` for every reader every ``interval_s`` seconds."""

    def __init__(self, readers: Sequence[SourceReader], interval_s: float = 0.5) -> None:
        self.readers = list(readers)
        self.interval_s = interval_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="stall-watchdog", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            for reader in self.readers:
                reader.check_stall()
