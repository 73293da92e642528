"""Admission of stream clients (video and events WebSockets, MJPEG): one slot per client, capped.

A slot is taken *before* the client is answered (WebSocket accept, HTTP 200) and given back in a
``finally`` when the stream ends, however it ends. :meth:`ClientSlots.try_acquire` contains no
``await``, and every caller runs on the server's event loop, so checking the cap and taking the slot
are one step: concurrent handshakes cannot all see a free slot and all get in.
"""

from __future__ import annotations

from collections.abc import Callable
from types import TracebackType

from service.api.metrics import ClientCounts


class Slot:
    """One admitted client; :meth:`release` gives the slot back (once: further calls do nothing)."""

    __slots__ = ("_pool", "camera", "released")

    def __init__(self, pool: ClientSlots, camera: str) -> None:
        self._pool = pool
        self.camera = camera
        self.released = False

    @property
    def kind(self) -> str:
        """``video``, ``events`` or ``mjpeg``."""
        return self._pool.kind

    def release(self) -> None:
        """Give the slot back (the first call only)."""
        if not self.released:
            self.released = True
            self._pool._release(self.camera)

    def dropped(self) -> None:
        """Count this client as dropped by the server for not reading (see ``http.client_send_timeout_s``)."""
        self._pool.counts.dropped[(self.camera, self._pool.kind)] += 1

    def __enter__(self) -> Slot:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()


class ClientSlots:
    """At most ``limit()`` clients of one ``kind`` at once, over all cameras (event loop only).

    The per-camera numbers live in ``counts.now[(camera, kind)]``, which ``/metrics`` reports.
    """

    def __init__(self, kind: str, counts: ClientCounts, limit: Callable[[], int]) -> None:
        self.kind = kind
        self.counts = counts
        self._limit = limit
        self._in_use = 0

    @property
    def limit(self) -> int:
        """The cap, read from the config at each admission."""
        return self._limit()

    @property
    def in_use(self) -> int:
        """Slots taken now, over all cameras."""
        return self._in_use

    def try_acquire(self, camera: str) -> Slot | None:
        """A slot for a client of ``camera``, or ``None`` when all ``limit`` are taken."""
        if self._in_use >= self._limit():
            return None
        self._in_use += 1
        self.counts.now[(camera, self.kind)] += 1
        return Slot(self, camera)

    def _release(self, camera: str) -> None:
        self._in_use -= 1
        self.counts.now[(camera, self.kind)] -= 1
