"""``GET /api/v1/cameras/{id}/history``: the count time series from the history store; the time range
query (``since``, ``until``, ``limit``) that the zone and line history routes share."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Annotated, TypeVar

from fastapi import APIRouter, Query
from starlette.concurrency import run_in_threadpool

from service import types
from service.api.deps import Camera, Context
from service.api.errors import ApiError
from service.api.schemas import HistoryDoc, HistoryPointDoc, error_responses
from service.errors import StoreError
from service.types import HistoryReader, iso_utc

router = APIRouter(prefix="/api/v1/cameras", tags=["history"])
T = TypeVar("T")

DEFAULT_WINDOW_S = 3600.0
MAX_LIMIT = 10_000


def parse_time(name: str, text: str) -> float:
    """ISO 8601 (offsets allowed, no offset means UTC) or epoch seconds; 422 ``invalid_time`` else."""
    try:
        return types.parse_time(name, text)
    except ValueError as err:
        raise ApiError(422, "invalid_time", str(err)) from None


Since = Annotated[
    str | None,
    Query(
        description="Start (inclusive): ISO 8601 or epoch seconds; default until - 1 h.",
        examples=["2026-01-01T11:00:00Z"],
    ),
]
Until = Annotated[
    str | None,
    Query(description="End (exclusive): ISO 8601 or epoch seconds; default now.", examples=["1767268800"]),
]
Limit = Annotated[int, Query(ge=1, le=MAX_LIMIT, description="Most points returned.")]
RowLimit = Annotated[int, Query(ge=1, le=MAX_LIMIT, description="Most rows returned (oldest first).")]


def time_range(since: str | None, until: str | None) -> tuple[float, float]:
    """``[start, end)`` in epoch seconds from the query (default: the last hour); 422 when a time is
    malformed (``invalid_time``) or ``since`` is not before ``until`` (``invalid_range``)."""
    end = parse_time("until", until) if until is not None else time.time()
    start = parse_time("since", since) if since is not None else end - DEFAULT_WINDOW_S
    if start >= end:
        raise ApiError(
            422, "invalid_range", f"since ({iso_utc(start)}) must be before until ({iso_utc(end)})"
        )
    return start, end


async def read_history(ctx: Context, read: Callable[[HistoryReader], T]) -> T:
    """``read(store)`` off the event loop (SQLite blocks); 503 ``history_unavailable`` when the store
    is disabled or the read fails."""
    if ctx.history is None:
        raise ApiError(503, "history_unavailable", "the history store is disabled")
    try:
        return await run_in_threadpool(read, ctx.history)
    except StoreError as err:
        raise ApiError(503, "history_unavailable", str(err)) from err


@router.get(
    "/{camera_id}/history",
    operation_id="get_history",
    response_model=HistoryDoc,
    responses=error_responses(401, 404, 422, 503),
)
async def get_history(
    cam: Camera,
    ctx: Context,
    since: Since = None,
    until: Until = None,
    step: Annotated[
        float | None,
        Query(
            gt=0, le=86_400 * 366, description="Seconds per bucket (mean, min, max); raw rows when absent."
        ),
    ] = None,
    limit: Limit = 1000,
) -> HistoryDoc:
    """Counts over ``[since, until)``, optionally downsampled into ``step``-second buckets."""
    start, end = time_range(since, until)
    points = await read_history(ctx, lambda h: h.query(cam.info.id, start, end, step, limit))
    return HistoryDoc(
        camera=cam.info.id,
        since=iso_utc(start),
        until=iso_utc(end),
        step=step,
        points=[
            HistoryPointDoc(
                start=iso_utc(p.start),
                t=p.start,
                count=p.count,
                smoothed=p.smoothed,
                min=p.minimum,
                max=p.maximum,
                samples=p.samples,
            )
            for p in points
        ],
    )
