"""``GET /api/v1/cameras``, ``.../{id}/count``, ``.../{id}/detections``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from fastapi import APIRouter
from fastapi.responses import Response

from service.api.context import ApiContext
from service.api.deps import Camera, Context
from service.api.schemas import (
    CameraSummary,
    CountDoc,
    CountingDoc,
    DetectionDoc,
    DetectionsDoc,
    VideoInfo,
    error_responses,
)
from service.hub import CameraHub
from service.types import SCHEMA_VERSION, iso_utc

router = APIRouter(prefix="/api/v1/cameras", tags=["cameras"])


def video_info(cam: CameraHub) -> VideoInfo | None:
    fmt = cam.video_format
    if fmt is None:
        return None
    return VideoInfo(
        width=fmt.width,
        height=fmt.height,
        fps=fmt.fps,
        codec=fmt.codec,
        mime=f'video/mp4; codecs="{fmt.codec}"',
    )


def summary(cam: CameraHub) -> CameraSummary:
    snap = cam.counts.latest
    return CameraSummary(
        id=cam.info.id,
        name=cam.info.name,
        source=cam.info.source,
        state=cam.state.value,
        fps=round(cam.fps_in, 3),
        detect_hz=round(cam.detect_hz, 3),
        count=snap.count if snap else None,
        smoothed=snap.smoothed if snap else None,
        timestamp=iso_utc(snap.timestamp) if snap else None,
        frame=snap.frame if snap else None,
        video=video_info(cam),
        tags=list(cam.info.tags),
        counting=counting_doc(cam),
    )


def counting_doc(cam: CameraHub) -> CountingDoc | None:
    """The camera's ``counting`` object (None before the daemon published one)."""
    status = cam.counting.latest
    return None if status is None else CountingDoc.model_validate(status.to_json())


F = TypeVar("F", bound=Callable[..., Any])


def camera_get(path: str, operation_id: str, model: Any) -> Callable[[F], F]:
    """``GET path`` answering ``model``, with the 401/404/422 error answers (one camera's routes)."""
    return router.get(
        path, operation_id=operation_id, response_model=model, responses=error_responses(401, 404, 422)
    )


@router.get(
    "", operation_id="list_cameras", response_model=list[CameraSummary], responses=error_responses(401)
)
async def list_cameras(ctx: Context) -> list[CameraSummary]:
    """Every configured camera in configuration order, with its state and latest count."""
    return [summary(cam) for cam in ctx.hub.cameras()]


@camera_get("/{camera_id}", "get_camera", CameraSummary)
async def get_camera(cam: Camera) -> CameraSummary:
    """One camera with its state and latest count."""
    return summary(cam)


@camera_get("/{camera_id}/count", "get_count", CountDoc)
async def get_count(cam: Camera, ctx: Context) -> Response:
    """The latest count (fields null before the camera's first detection pass)."""
    return Response(count_body(ctx, cam), media_type="application/json")


def count_body(ctx: ApiContext, cam: CameraHub) -> bytes:
    """The count document as JSON bytes, serialised once per new snapshot (dashboards poll this)."""
    snap, counting = cam.counts.latest, cam.counting.latest
    cached = ctx.count_bodies.get(cam.info.id)
    if cached is not None and cached[0] is snap and cached[2] is counting:
        return cached[1]
    if snap is None:
        doc = CountDoc(
            v=SCHEMA_VERSION, camera=cam.info.id, count=None, smoothed=None, timestamp=None, frame=None,
            counting=counting_doc(cam),
        )  # fmt: skip
    else:
        doc = CountDoc(
            v=SCHEMA_VERSION,
            camera=cam.info.id,
            count=snap.count,
            smoothed=snap.smoothed,
            timestamp=iso_utc(snap.timestamp),
            frame=snap.frame,
            carried=snap.carried,
            carried_s=round(snap.carried_s or 0.0, 3),
            counting=counting_doc(cam),
        )
    body = doc.model_dump_json().encode()
    ctx.count_bodies[cam.info.id] = (snap, body, counting)
    return body


@camera_get("/{camera_id}/detections", "get_detections", DetectionsDoc)
async def get_detections(cam: Camera) -> DetectionsDoc:
    """The latest boxes ``[cx, cy, w, h, degrees clockwise]`` (original pixels) and scores."""
    snap = cam.counts.latest
    if snap is None:
        return DetectionsDoc(
            v=SCHEMA_VERSION, camera=cam.info.id, timestamp=None, frame=None, count=None, detections=[]
        )
    return DetectionsDoc(
        v=SCHEMA_VERSION,
        camera=cam.info.id,
        timestamp=iso_utc(snap.timestamp),
        frame=snap.frame,
        count=snap.count,
        detections=[
            DetectionDoc(bbox=[round(v, 2) for v in d.box], score=round(d.score, 4), track_id=d.track_id)
            for d in snap.detections
        ],
    )
