"""Bounded hand-over buffers between a producer's thread (the pipeline) and a publisher thread.

``put`` never blocks and never grows memory: a producer pays one lock and a dict/deque operation.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Hashable
from typing import Generic, TypeVar

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class LatestMailbox(Generic[K, V]):
    """The latest value per key; a newer value replaces an unsent older one (counted in ``replaced``).

    Right for state such as counts: a consumer that falls behind skips to the newest value.
    """

    def __init__(self, wake: threading.Event | None = None) -> None:
        self._lock = threading.Lock()
        self._items: dict[K, V] = {}
        self._wake = wake if wake is not None else threading.Event()
        self.replaced = 0
        self.accepted = 0

    @property
    def wake(self) -> threading.Event:
        return self._wake

    def put(self, key: K, value: V) -> None:
        with self._lock:
            if key in self._items:
                self.replaced += 1
            self._items[key] = value
            self.accepted += 1
        self._wake.set()

    def take_all(self) -> list[tuple[K, V]]:
        """Everything pending, in first-put order of the keys, and empty the box."""
        with self._lock:
            items, self._items = list(self._items.items()), {}
        return items

    def __len__(self) -> int:
        return len(self._items)


class DropOldest(Generic[V]):
    """A FIFO of at most ``capacity`` items; a put into a full one drops the oldest (``dropped``)."""

    def __init__(self, capacity: int, wake: threading.Event | None = None) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self._items: deque[V] = deque(maxlen=capacity)
        self._lock = threading.Lock()
        self._wake = wake if wake is not None else threading.Event()
        self.capacity = capacity
        self.dropped = 0
        self.accepted = 0

    @property
    def wake(self) -> threading.Event:
        return self._wake

    def put(self, value: V) -> None:
        with self._lock:
            if len(self._items) == self.capacity:
                self.dropped += 1
            self._items.append(value)
            self.accepted += 1
        self._wake.set()

    def take_all(self) -> list[V]:
        with self._lock:
            items = list(self._items)
            self._items.clear()
        return items

    def __len__(self) -> int:
        return len(self._items)
