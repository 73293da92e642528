"""``GET /api/v1/health``."""

from __future__ import annotations

import time

from fastapi import APIRouter

from service.api.deps import Context
from service.api.schemas import Health, error_responses
from service.types import CameraState

router = APIRouter(tags=["health"])

_BAD_STATES = {CameraState.FAILED, CameraState.RECONNECTING, CameraState.STALLED}


@router.get(
    "/api/v1/health", operation_id="get_health", response_model=Health, responses=error_responses(401)
)
async def get_health(ctx: Context) -> Health:
    """200 whenever the process serves; ``status`` is ``degraded`` when a part or camera is not working."""
    cameras = {cam.info.id: cam.state.value for cam in ctx.hub.cameras()}
    degraded = dict(ctx.hub.degraded)
    for cam in ctx.hub.cameras():
        if cam.state in _BAD_STATES:
            status = cam.status.latest
            degraded[f"camera:{cam.info.id}"] = f"{cam.state.value}" + (
                f": {status.detail}" if status and status.detail else ""
            )
    return Health(
        status="degraded" if degraded else "ok",
        degraded=degraded,
        cameras=cameras,
        uptime_s=round(time.time() - ctx.started, 3),
    )
