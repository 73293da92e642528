"""One thread that notices stalled cameras while their readers are blocked inside FFmpeg."""

from __future__ import annotations

from collections.abc import Sequence

from service.sources.reader import SourceReader
from service.worker import Worker


class StallWatchdog(Worker):
    """Calls ``reader.check_stall()`` for every reader every ``interval_s`` seconds."""

    def __init__(self, readers: Sequence[SourceReader], interval_s: float = 0.5) -> None:
        self.readers = list(readers)
        self.interval_s = interval_s
        super().__init__("stall-watchdog")

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            for reader in self.readers:
                reader.check_stall()
