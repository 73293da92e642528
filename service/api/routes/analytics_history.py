"""``GET /api/v1/cameras/{id}/zones/{zone}/history`` and ``.../lines/{line}/history``: a zone's
completed visits and a line's counted crossings in a time range, from the history store, each with
a summary over the whole range (visits and dwell; in/out totals). The documents are built by
:mod:`service.store.events` (the Zenoh queryables send the same); the models here describe them."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Path
from pydantic import BaseModel, ConfigDict, Field

from service.api.deps import Camera, Context
from service.api.errors import ApiError
from service.api.routes.history import RowLimit, Since, Until, read_history, time_range
from service.api.schemas import error_responses, example
from service.store.events import line_history_document, zone_history_document
from service.types import SCHEMA_VERSION

router = APIRouter(prefix="/api/v1/cameras", tags=["history"])

FigureId = Annotated[
    str,
    Path(
        description="Zone or line id from the camera's configuration.",
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9_-]+$",
        examples=["door"],
    ),
]
RESPONSES = error_responses(401, 404, 422, 503, s404="Unknown camera, zone or line.")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _RangeDoc(_Model):
    """What the zone and line history documents share."""

    v: int = Field(SCHEMA_VERSION, description="Document schema version.")
    camera: str = Field(description="Camera id.")
    since: str = Field(description="Start of the window (ISO 8601 UTC, inclusive).")
    until: str = Field(description="End of the window (ISO 8601 UTC, exclusive).")
    truncated: bool = Field(description="The window holds more rows than were returned (raise limit).")


class VisitDoc(_Model):
    """One completed visit: a tracked person's stay in the zone."""

    track_id: int = Field(description="The person's track id (ids restart with the daemon).")
    entered_at: str = Field(description="ISO 8601 UTC time the person was first seen inside.")
    left_at: str = Field(description="ISO 8601 UTC time the person was last seen inside.")
    dwell_s: float = Field(description="Seconds inside (left_at - entered_at).")


class VisitSummaryDoc(_Model):
    """Every visit that ended in the window (not only the rows returned)."""

    visits: int = Field(description="Completed visits.")
    mean_dwell_s: float = Field(description="Mean dwell in seconds (0 without visits).")
    max_dwell_s: float = Field(description="Longest dwell in seconds (0 without visits).")


class ZoneHistoryDoc(_RangeDoc):
    """A zone's completed visits that ended in ``[since, until)``, oldest first."""

    model_config = example(
        {
            "v": 1,
            "camera": "lobby",
            "zone": "desk",
            "since": "2026-01-01T11:00:00.000Z",
            "until": "2026-01-01T12:00:00.000Z",
            "truncated": False,
            "summary": {"visits": 1, "mean_dwell_s": 42.5, "max_dwell_s": 42.5},
            "visits": [
                {
                    "track_id": 17,
                    "entered_at": "2026-01-01T11:20:00.000Z",
                    "left_at": "2026-01-01T11:20:42.500Z",
                    "dwell_s": 42.5,
                }
            ],
        }
    )
    zone: str = Field(description="Zone id.")
    summary: VisitSummaryDoc
    visits: list[VisitDoc] = Field(description="Visits by the time they ended, at most limit.")


class CrossingEventDoc(_Model):
    """One counted crossing."""

    track_id: int = Field(description="The person's track id (ids restart with the daemon).")
    direction: Literal["in", "out"] = Field(description="'in': to the line's in side; 'out': back.")
    timestamp: str = Field(description="ISO 8601 UTC time of the detection pass that counted it.")


class CrossingSummaryDoc(_Model):
    """Every crossing in the window (not only the rows returned)."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True, serialize_by_alias=True)
    total_in: int = Field(alias="in", description="Crossings to the in side in the window.")
    total_out: int = Field(alias="out", description="Crossings to the other side in the window.")


class LineHistoryDoc(_RangeDoc):
    """A line's counted crossings in ``[since, until)``, oldest first."""

    model_config = example(
        {
            "v": 1,
            "camera": "lobby",
            "line": "door",
            "since": "2026-01-01T11:00:00.000Z",
            "until": "2026-01-01T12:00:00.000Z",
            "truncated": False,
            "summary": {"in": 1, "out": 0},
            "crossings": [{"track_id": 17, "direction": "in", "timestamp": "2026-01-01T11:19:58.250Z"}],
        }
    )
    line: str = Field(description="Line id.")
    summary: CrossingSummaryDoc
    crossings: list[CrossingEventDoc] = Field(description="Crossings in time order, at most limit.")


@router.get(
    "/{camera_id}/zones/{zone_id}/history",
    operation_id="get_zone_history",
    response_model=ZoneHistoryDoc,
    responses=RESPONSES,
)
async def get_zone_history(
    cam: Camera,
    ctx: Context,
    zone_id: FigureId,
    since: Since = None,
    until: Until = None,
    limit: RowLimit = 1000,
) -> ZoneHistoryDoc:
    """The zone's completed visits (each person's stay: in, out, dwell) that ended in the window,
    and the visits, mean and longest dwell over the whole window."""
    if zone_id not in cam.info.zones:
        raise ApiError(404, "unknown_zone", f"camera {cam.info.id!r} has no zone {zone_id!r}")
    start, end = time_range(since, until)
    found = await read_history(ctx, lambda h: h.zone_visits(cam.info.id, zone_id, start, end, limit))
    return ZoneHistoryDoc.model_validate(zone_history_document(cam.info.id, zone_id, start, end, found))


@router.get(
    "/{camera_id}/lines/{line_id}/history",
    operation_id="get_line_history",
    response_model=LineHistoryDoc,
    responses=RESPONSES,
)
async def get_line_history(
    cam: Camera,
    ctx: Context,
    line_id: FigureId,
    since: Since = None,
    until: Until = None,
    limit: RowLimit = 1000,
) -> LineHistoryDoc:
    """The line's counted crossings in the window and the in/out totals over the whole window."""
    if line_id not in cam.info.lines:
        raise ApiError(404, "unknown_line", f"camera {cam.info.id!r} has no line {line_id!r}")
    start, end = time_range(since, until)
    found = await read_history(ctx, lambda h: h.line_crossings(cam.info.id, line_id, start, end, limit))
    return LineHistoryDoc.model_validate(line_history_document(cam.info.id, line_id, start, end, found))
