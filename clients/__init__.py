"""Clients of the occupancy daemon: the web pages (``clients/web``, served by the daemon), the
Python client (:mod:`clients.client`) and ``occupancy watch`` (:mod:`clients.watch`).

Nothing here imports ``service``: the client works against any daemon over HTTP or Zenoh. Names are
loaded lazily so that ``occupancy --help`` stays fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from clients.http_client import OccupancyClient
    from clients.results import ClientError
    from clients.zenoh_client import ZenohOccupancyClient

_EXPORTS = {
    "OccupancyClient": "clients.http_client",
    "ZenohOccupancyClient": "clients.zenoh_client",
    "ClientError": "clients.results",
}

__all__ = ["ClientError", "OccupancyClient", "ZenohOccupancyClient"]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'clients' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
