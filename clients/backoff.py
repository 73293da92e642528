"""Exponential retry delays with jitter, never zero and never past the cap.

One implementation for every retry loop: the daemon's camera reconnects and history-store opens, its
Zenoh session, and ``occupancy watch``. Like :mod:`clients.wire` it imports nothing but the standard
library, so the service may import it.
"""

from __future__ import annotations

import random


class Backoff:
    """Delays around ``minimum * 2**k`` seconds (+-``jitter``), always within ``[minimum, maximum]``.

    With the defaults every delay is between 1 s and 30 s: never zero, never a tight loop, and
    cameras that failed together do not retry in step. ``reset()`` after a try has succeeded starts
    the series over. It is also an endless iterator: ``next(backoff)`` is ``backoff.next()``.
    """

    def __init__(
        self,
        minimum: float = 1.0,
        maximum: float = 30.0,
        *,
        jitter: float = 0.25,
        rng: random.Random | None = None,
    ) -> None:
        if minimum <= 0 or maximum <= 0:
            raise ValueError("backoff delays must be positive")
        self.minimum, self.maximum = min(minimum, maximum), maximum
        self.jitter = jitter
        self._rng = rng or random.Random()
        self.attempt = 0

    def next(self) -> float:
        """The delay in seconds before the next try."""
        base = min(self.maximum, self.minimum * 2.0 ** min(self.attempt, 30))
        self.attempt += 1
        jittered = base * (1.0 + self.jitter * (2.0 * self._rng.random() - 1.0))
        return min(self.maximum, max(self.minimum, jittered))

    def reset(self) -> None:
        self.attempt = 0

    def __iter__(self) -> Backoff:
        return self

    def __next__(self) -> float:
        return self.next()
