"""Hand items from a producer thread (the pipeline) to the API's event loop without blocking it.

The producer appends to a bounded deque and schedules at most one wake-up of the loop at a time
(``loop.call_soon_threadsafe``); the loop drains everything that arrived in one batch. When the loop
falls behind, the oldest items are dropped and counted: the producer never waits.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class LoopInbox(Generic[T]):
    """Bounded thread -> event loop handoff; ``handler(items, dropped)`` runs on the loop."""

    def __init__(
        self, loop: asyncio.AbstractEventLoop, handler: Callable[[list[T], int], None], maxlen: int = 256
    ) -> None:
        self._loop = loop
        self._handler = handler
        self._items: deque[T] = deque(maxlen=maxlen)
        self._scheduled = False
        self.dropped = 0
        self._dropped_seen = 0

    def put(self, item: T) -> None:
        """Any thread; returns at once."""
        if len(self._items) == self._items.maxlen:
            self.dropped += 1
        self._items.append(item)
        if not self._scheduled:
            self._scheduled = True
            with contextlib.suppress(RuntimeError):  # a closed loop: the API is gone
                self._loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:
        self._scheduled = False
        items: list[T] = []
        while self._items:
            items.append(self._items.popleft())
        dropped, self._dropped_seen = self.dropped - self._dropped_seen, self.dropped
        if items or dropped:
            self._handler(items, dropped)
