"""Thread priorities: counts come first, so the frame path yields the CPU to the detector when short."""

from __future__ import annotations

import logging
import os
import threading

log = logging.getLogger(__name__)

FRAME_PATH_NICE = 5
"""Niceness added to reader and output threads (Linux applies it per thread); 0 turns it off."""


def lower_current_thread(nice: int = FRAME_PATH_NICE) -> bool:
    """Raise the calling thread's niceness by ``nice`` (best effort; False where unsupported)."""
    if nice <= 0 or not hasattr(os, "setpriority"):
        return False
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + nice))
    except OSError as err:
        log.debug("cannot lower thread priority: %s", err)
        return False
    return True
