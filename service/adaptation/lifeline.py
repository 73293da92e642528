"""The adaptation child's tie to the daemon: it ends when the daemon does, even by SIGKILL.

``die_with_parent(pid)`` runs in the child (``occupancy adapt --parent-pid PID``): on Linux it asks
the kernel for SIGTERM when the parent goes (``prctl(PR_SET_PDEATHSIG)``); everywhere, a daemon
thread checks once a second that the parent is still ``pid`` and ends the process when it is not (an
orphan is re-parented). A parent that was already gone before the call ends the child at once.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
from pathlib import Path

PR_SET_PDEATHSIG = 1
POLL_S = 1.0


def _watch(parent_pid: int) -> None:
    stop = threading.Event()
    while not stop.wait(POLL_S):
        if os.getppid() != parent_pid:
            os._exit(143)  # as if SIGTERM ended it


def die_with_parent(parent_pid: int) -> None:
    """End this process when ``parent_pid`` (its parent) ends (see the module docstring)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(143)
    threading.Thread(target=_watch, args=(parent_pid,), name="lifeline", daemon=True).start()


def stale_child(pid_file: os.PathLike[str] | str, folder: str) -> int | None:
    """The pid in ``pid_file`` when that process still runs an adaptation of ``folder`` (a child left
    by a daemon that was killed), else None."""
    try:
        pid = int(Path(pid_file).read_text().strip())
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except (OSError, ValueError):
        return None
    return pid if "adapt" in cmdline and any(folder in arg for arg in cmdline) else None
