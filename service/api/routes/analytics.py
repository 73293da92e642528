"""``GET /api/v1/cameras/{id}/zones`` and ``.../{id}/lines``: each zone's count and dwell times,
each counting line's in/out totals, as of the camera's latest detection pass."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field

from service.api.deps import Camera
from service.api.schemas import error_responses
from service.types import SCHEMA_VERSION, CountSnapshot, iso_utc

router = APIRouter(prefix="/api/v1/cameras", tags=["cameras"])
_Route = TypeVar("_Route", bound=Callable[..., Any])


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ZoneDoc(_Model):
    """One zone: the tracked people inside and how long they have been there."""

    zone: str = Field(description="The zone's id from the configuration.")
    count: int = Field(description="Confirmed tracks whose box centre is inside.")
    mean_dwell_s: float = Field(description="Mean time inside of the people now inside, seconds (0: none).")
    max_dwell_s: float = Field(description="Longest time inside of the people now inside, seconds.")
    track_ids: list[int] = Field(description="Track ids of the people inside.")


class _PassDoc(_Model):
    """The fields of a camera's latest detection pass that the zones and lines documents share."""

    v: int = SCHEMA_VERSION
    camera: str
    timestamp: str | None = Field(description="ISO 8601 UTC time of the pass (null before the first).")
    frame: int | None = Field(description="Source frame index of the pass.")


class ZonesDoc(_PassDoc):
    """The camera's zones (empty before the first pass or without zones)."""

    zones: list[ZoneDoc]


class CrossingDoc(_Model):
    track_id: int = Field(description="The track that crossed.")
    direction: str = Field(description="'in' or 'out'.")


class LineDoc(_Model):
    """One counting line: in/out totals and the crossings of the latest pass."""

    line: str = Field(description="The line's id from the configuration.")
    total_in: int = Field(alias="in", description="Crossings to the line's in side since the start.")
    total_out: int = Field(alias="out", description="Crossings to the other side since the start.")
    crossings: list[CrossingDoc] = Field(description="Crossings completed in the latest pass.")

    model_config = ConfigDict(extra="forbid", populate_by_name=True, serialize_by_alias=True)


class LinesDoc(_PassDoc):
    """The camera's counting lines (empty before the first pass or without lines)."""

    lines: list[LineDoc]


def _timestamp(snap: CountSnapshot | None) -> str | None:
    return None if snap is None else iso_utc(snap.timestamp)


def _frame(snap: CountSnapshot | None) -> int | None:
    return None if snap is None else snap.frame


def _get(path: str, operation_id: str, model: type[BaseModel]) -> Callable[[_Route], _Route]:
    """``GET /api/v1/cameras{path}`` answering ``model``, with the camera routes' error responses."""
    return router.get(
        path, operation_id=operation_id, response_model=model, responses=error_responses(401, 404, 422)
    )


@_get("/{camera_id}/zones", "get_zones", ZonesDoc)
async def get_zones(cam: Camera) -> ZonesDoc:
    """Each zone's count of tracked people and their dwell times (mean and longest)."""
    snap = cam.counts.latest
    zones = [ZoneDoc.model_validate(z.to_json()) for z in snap.zones] if snap is not None else []
    return ZonesDoc(camera=cam.info.id, timestamp=_timestamp(snap), frame=_frame(snap), zones=zones)


@_get("/{camera_id}/lines", "get_lines", LinesDoc)
async def get_lines(cam: Camera) -> LinesDoc:
    """Each counting line's in/out totals and the crossings of the latest pass."""
    snap = cam.counts.latest
    lines = [LineDoc.model_validate(line.to_json()) for line in snap.lines] if snap is not None else []
    return LinesDoc(camera=cam.info.id, timestamp=_timestamp(snap), frame=_frame(snap), lines=lines)
