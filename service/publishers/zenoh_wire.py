"""What the Zenoh side puts on the wire, apart from the JSON documents in ``service.types``.

The video attachment (``{prefix}/{camera}/video``) is defined once, in :mod:`clients.wire`: the
daemon writes it with that module and the client reads it with the same one.

History query (``{prefix}/{camera}/history?since=..;until=..;step=..;limit=..``): times are epoch
seconds or ISO 8601 (no offset means UTC); ``until`` defaults to now, ``since`` to ``until`` - 1 h,
``step`` (seconds per bucket) to raw rows, ``limit`` to 1000 (at most 10000). The reply is one JSON
document ``{"v", "camera", "since", "until", "step", "points": [{"start", "t", "count", "smoothed",
"min", "max", "samples"}, ...]}`` (the same as ``GET /api/v1/cameras/{id}/history``); a bad
parameter gets ``reply_err`` with ``{"v", "error", "detail"}``.

Zone and line history queries (``{prefix}/{camera}/zones/{zone}/history?since=..;until=..;limit=..``
and ``{prefix}/{camera}/lines/{line}/history?..``): the same ``since``, ``until`` and ``limit``, no
``step``. The reply is the document of ``GET /api/v1/cameras/{id}/zones/{zone}/history`` (or
``.../lines/{line}/history``), built by :func:`service.store.events.zone_history_document` (or
``line_history_document``); a zone or line the camera does not have gets ``reply_err`` with error
``unknown_zone`` (``unknown_line``), a bad parameter ``bad_parameter``, no store
``history_unavailable``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from service import types
from service.types import SCHEMA_VERSION, CameraId, HistoryPoint, iso_utc

HISTORY_DEFAULT_WINDOW_S = 3600.0
HISTORY_DEFAULT_LIMIT = 1000
HISTORY_MAX_LIMIT = 10_000


class BadQuery(ValueError):
    """A query parameter is malformed; the message says which and why."""


@dataclass(frozen=True, slots=True)
class RangeRequest:
    """A checked time range and row limit (epoch seconds, ``since < until``)."""

    since: float
    until: float
    limit: int


@dataclass(frozen=True, slots=True)
class HistoryRequest:
    since: float
    until: float
    step: float | None
    limit: int


def parse_time(name: str, text: str) -> float:
    """``"1767268800"`` or ``"2026-01-01T12:00:00Z"`` -> epoch seconds; :class:`BadQuery` otherwise."""
    try:
        return types.parse_time(name, text)
    except ValueError as err:
        raise BadQuery(str(err)) from None


def _reject_unknown(params: dict[str, str], expected: tuple[str, ...]) -> None:
    """:class:`BadQuery` for a parameter not in ``expected`` (zenoh's own ``_...`` ones pass)."""
    unknown = sorted(set(params) - set(expected) - {k for k in params if k.startswith("_")})
    if unknown:
        raise BadQuery(f"unknown parameter(s) {', '.join(unknown)}; expected {', '.join(expected)}")


def _range(params: dict[str, str], now: float | None) -> RangeRequest:
    until = parse_time("until", params["until"]) if params.get("until") else (now or time.time())
    since = parse_time("since", params["since"]) if params.get("since") else until - HISTORY_DEFAULT_WINDOW_S
    if since >= until:
        raise BadQuery(f"since ({iso_utc(since)}) must be before until ({iso_utc(until)})")
    limit = HISTORY_DEFAULT_LIMIT
    if params.get("limit"):
        try:
            limit = int(params["limit"])
        except ValueError:
            raise BadQuery(f"limit: {params['limit']!r} is not an integer") from None
        if not 1 <= limit <= HISTORY_MAX_LIMIT:
            raise BadQuery(f"limit: must be between 1 and {HISTORY_MAX_LIMIT}")
    return RangeRequest(since, until, limit)


def parse_range_request(params: dict[str, str], *, now: float | None = None) -> RangeRequest:
    """The zone and line history queries' parameters (``since``, ``until``, ``limit``; see the
    module docstring) -> a checked request."""
    _reject_unknown(params, ("since", "until", "limit"))
    return _range(params, now)


def parse_history_request(params: dict[str, str], *, now: float | None = None) -> HistoryRequest:
    """The history query's parameters (see the module docstring) -> a checked request."""
    _reject_unknown(params, ("since", "until", "step", "limit"))
    window = _range(params, now)
    step: float | None = None
    if params.get("step"):
        try:
            step = float(params["step"])
        except ValueError:
            raise BadQuery(f"step: {params['step']!r} is not a number of seconds") from None
        if not math.isfinite(step) or not 0 < step <= 86_400 * 366:
            raise BadQuery(f"step: {params['step']!r} must be > 0 and at most a year in seconds")
    return HistoryRequest(window.since, window.until, step, window.limit)


def history_document(
    camera: CameraId, request: HistoryRequest, points: list[HistoryPoint]
) -> dict[str, object]:
    """The history reply (same fields as the HTTP history document, plus ``"v"``)."""
    return {
        "v": SCHEMA_VERSION,
        "camera": camera,
        "since": iso_utc(request.since),
        "until": iso_utc(request.until),
        "step": request.step,
        "points": [
            {
                "start": iso_utc(p.start),
                "t": p.start,
                "count": p.count,
                "smoothed": p.smoothed,
                "min": p.minimum,
                "max": p.maximum,
                "samples": p.samples,
            }
            for p in points
        ],
    }


def error_document(error: str, detail: str) -> dict[str, object]:
    """The payload of a ``reply_err``: ``{"v", "error": short code, "detail": one line}``."""
    return {"v": SCHEMA_VERSION, "error": error, "detail": detail}
