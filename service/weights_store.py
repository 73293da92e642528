"""The last known good copy of each weights file, in ``{data_dir}/weights-good/``.

``keep(source, stamp)`` stores the bytes of a file that just loaded (one ``<sha256><suffix>`` file per
content, written atomically) and points ``source``'s entry in ``index.json`` at them; ``copy_of(source)``
is that copy, or None when the file never loaded here. Copies that no entry points at are deleted, so
the folder holds one copy per weights file in use. Keeping a copy is best effort: a copy is written only
while the disk keeps ``KEEP_FREE_BYTES`` free after it (the history database keeps its room), and a
full or read-only data dir is logged, never raised.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from models.files import atomic_write
from service.types import iso_utc

log = logging.getLogger(__name__)

FOLDER = "weights-good"
INDEX = "index.json"
KEEP_FREE_BYTES = 64 << 20
"""A new copy is written only when the data dir's disk keeps this much free after it."""
_COPY_NAME = re.compile(r"^[0-9a-f]{64}\.[A-Za-z0-9]+$")

Stamp = tuple[int, int, int]
"""``(inode, mtime_ns, size)``: a file replaced or rewritten since has another stamp."""


def file_stamp(path: Path) -> Stamp | None:
    """The file's ``Stamp`` now; None when it cannot be read."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


@dataclass(frozen=True)
class GoodCopy:
    """A stored copy of a weights file that loaded."""

    path: Path
    sha256: str
    saved: str
    """When it was stored (ISO 8601, UTC)."""


class WeightsStore:
    """The copies and their index under ``data_dir / FOLDER``; thread-safe."""

    def __init__(self, data_dir: Path) -> None:
        self.folder = data_dir / FOLDER
        self._lock = threading.Lock()

    def copy_of(self, source: Path) -> GoodCopy | None:
        """The last good copy of ``source`` (None when there is none, or it is gone)."""
        with self._lock:
            entry = self._index().get(_key(source))
        if entry is None:
            return None
        copy = GoodCopy(self.folder / entry["copy"], entry["sha256"], entry["saved"])
        return copy if copy.path.is_file() else None

    def keep(self, source: Path, stamp: Stamp | None) -> GoodCopy | None:
        """Store ``source`` as its last good copy if it is still the file stamped ``stamp`` (the one
        that loaded); the copy, or None when none was kept (logged)."""
        try:
            with source.open("rb") as fh:
                st = os.fstat(fh.fileno())
                if stamp is None or (st.st_ino, st.st_mtime_ns, st.st_size) != stamp:
                    return None  # replaced since it loaded: the watcher loads the new one next
                data = fh.read()
            with self._lock:
                return self._store(source, data)
        except OSError as err:
            log.warning("no last good copy of %s kept: %s", source, err)
            return None

    def _store(self, source: Path, data: bytes) -> GoodCopy | None:
        sha = hashlib.sha256(data).hexdigest()
        index = self._index()
        key = _key(source)
        entry = index.get(key)
        name = f"{sha}{source.suffix.lower() or '.pt'}"
        target = self.folder / name
        if entry is not None and entry["copy"] == name and target.is_file():
            return GoodCopy(target, sha, entry["saved"])
        if not target.is_file():
            free = shutil.disk_usage(_existing(self.folder)).free
            if free - len(data) < KEEP_FREE_BYTES:
                log.warning(
                    "no last good copy of %s kept: %.0f MiB free in %s, %.0f MiB kept free",
                    source,
                    free / 2**20,
                    self.folder.parent,
                    KEEP_FREE_BYTES / 2**20,
                )
                return None
            self.folder.mkdir(parents=True, exist_ok=True)
            atomic_write(target, lambda fh: fh.write(data), binary=True)
        index[key] = {"copy": name, "sha256": sha, "saved": iso_utc(time.time())}
        atomic_write(self.folder / INDEX, lambda fh: json.dump({"files": index}, fh, indent=1), binary=False)
        self._prune({e["copy"] for e in index.values()})
        log.info("kept %s as the last good copy of %s", target, source)
        return GoodCopy(target, sha, index[key]["saved"])

    def _index(self) -> dict[str, dict[str, str]]:
        path = self.folder / INDEX
        try:
            files = json.loads(path.read_text(encoding="utf-8"))["files"]
            return {
                str(k): {f: str(v[f]) for f in ("copy", "sha256", "saved")}
                for k, v in files.items()
                if _COPY_NAME.match(str(v["copy"]))
            }
        except FileNotFoundError:
            return {}
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
            log.warning("%s is unreadable, starting a new one: %s", path, err)
            return {}

    def _prune(self, wanted: set[str]) -> None:
        for path in self.folder.iterdir():
            if _COPY_NAME.match(path.name) and path.name not in wanted:
                path.unlink(missing_ok=True)


def _key(source: Path) -> str:
    """A weights file's entry in the index: its absolute path as configured (links not followed)."""
    return str(source.absolute())


def _existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (for ``disk_usage`` before the folder is made)."""
    while not path.exists() and path.parent != path:
        path = path.parent
    return path
