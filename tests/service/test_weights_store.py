"""The last-known-good store on real files: one copy per content, pruned, only of the file that loaded,
and never at the cost of a small data dir's room."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import tmpfs

from service.weights_store import FOLDER, INDEX, WeightsStore, file_stamp

small_disk = tmpfs.small_disk  # the fixture: a 512 KiB tmpfs (root only)


def test_a_kept_file_has_one_copy_per_content_and_old_copies_go(tmp_path: Path) -> None:
    store = WeightsStore(tmp_path / "data")
    source = tmp_path / "site.pt"
    source.write_bytes(b"first")
    first = store.keep(source, file_stamp(source))
    assert first is not None and first.path.read_bytes() == b"first"
    assert store.copy_of(source) == first

    source.write_bytes(b"second, longer")
    second = store.keep(source, file_stamp(source))
    assert second is not None and second.path.read_bytes() == b"second, longer"
    assert not first.path.exists()  # no entry points at it any more
    index = json.loads((tmp_path / "data" / FOLDER / INDEX).read_text())["files"]
    assert index == {
        str(source.absolute()): {"copy": second.path.name, "sha256": second.sha256, "saved": second.saved}
    }


def test_a_file_replaced_after_it_loaded_is_not_kept(tmp_path: Path) -> None:
    store = WeightsStore(tmp_path / "data")
    source = tmp_path / "site.pt"
    source.write_bytes(b"the one that loaded")
    stamp = file_stamp(source)
    tmp = tmp_path / "new.pt"
    tmp.write_bytes(b"a newer one, not loaded yet")
    os.replace(tmp, source)
    assert store.keep(source, stamp) is None
    assert store.copy_of(source) is None


def test_an_unreadable_index_starts_over(tmp_path: Path) -> None:
    store = WeightsStore(tmp_path / "data")
    (tmp_path / "data" / FOLDER).mkdir(parents=True)
    (tmp_path / "data" / FOLDER / INDEX).write_text("{not json")
    source = tmp_path / "site.pt"
    source.write_bytes(b"weights")
    assert store.copy_of(source) is None
    kept = store.keep(source, file_stamp(source))
    assert kept is not None and store.copy_of(source) == kept


def test_no_copy_on_a_small_data_dir(
    small_disk: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    store = WeightsStore(small_disk / "data")
    source = tmp_path / "site.pt"
    source.write_bytes(b"weights")
    assert store.keep(source, file_stamp(source)) is None
    assert not (small_disk / "data").exists()  # nothing written, not even the folder
    assert "no last good copy" in caplog.text
