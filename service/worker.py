"""``Worker``: one daemon thread running ``_run`` until asked to stop (the camera readers, the stall
watchdog and the per-camera output threads are each one)."""

from __future__ import annotations

import threading


class Worker:
    """``start()`` the thread, ``stop()`` asks ``_run`` to return (it watches ``self._stop``), and
    ``join(timeout)`` says whether the thread has ended."""

    def __init__(self, name: str) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _run(self) -> None:
        raise NotImplementedError
