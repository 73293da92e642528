"""A decoded frame as it travels from a source to the pipeline, and the one-slot mailbox between them."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded source frame.

    ``image`` is ``[H, W, 3]`` uint8 BGR at working resolution (the source's size scaled down so its
    longest side is at most the configured work size); ``scale`` is original pixels per working pixel
    (``>= 1``), so boxes found on ``image`` times ``scale`` are in original pixels. ``arrival`` is
    ``time.monotonic()`` when decoding finished; ``timestamp`` the wall-clock time then; ``index``
    counts frames from 0 over the source's life (across reconnects).
    """

    image: np.ndarray
    index: int
    arrival: float
    timestamp: float
    scale: float = 1.0
    original_size: tuple[int, int] = (0, 0)
    """``(width, height)`` of the source frame in its own pixels."""
    source_fps: float = 0.0
    """The source's nominal frame rate (0 when it does not say)."""


class LatestFrame:
    """A one-slot mailbox: ``put`` replaces the frame, ``take`` waits for one not taken yet.

    The slot holds only the newest frame, so a slow consumer never makes memory grow; a frame
    replaced before it was taken counts in ``dropped``. ``peek`` reads the newest frame without
    taking it (the detection worker samples, the encoder takes every frame it can).
    """

    def __init__(self, on_put: Callable[[], None] | None = None) -> None:
        self._on_put = on_put
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._taken = True
        self._closed = False
        self.put_count = 0
        self.dropped = 0

    def put(self, frame: Frame) -> None:
        with self._cond:
            if not self._taken:
                self.dropped += 1
            self._frame, self._taken = frame, False
            self.put_count += 1
            self._cond.notify_all()
        if self._on_put is not None:
            self._on_put()

    def take(self, timeout: float | None = None) -> Frame | None:
        """The newest frame not taken yet, waiting up to ``timeout`` s; None on timeout or close."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while self._taken and not self._closed:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._cond.wait(remaining)
            if self._closed and self._taken:
                return None
            self._taken = True
            return self._frame

    def peek(self) -> Frame | None:
        return self._frame

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Wake every waiter; ``take`` returns None from now on once the slot is empty."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
