"""Count history in SQLite (WAL): one row per camera per second, written in batches by its own thread."""

from service.store.history import HistoryStore

__all__ = ["HistoryStore"]
