"""``GET /api/v1/health``.

With a token configured and ``http.open_health`` on, a caller without the token gets only the status
(``ok``/``degraded``): camera ids, states and error details are for token holders.
"""

from __future__ import annotations

import time
from typing import Literal

from fastapi import APIRouter, Request

from service.api.auth import token_ok
from service.api.deps import Context
from service.api.schemas import Health, HealthSummary, error_responses
from service.types import CameraState

router = APIRouter(tags=["health"])

_BAD_STATES = {CameraState.FAILED, CameraState.RECONNECTING, CameraState.STALLED}


@router.get(
    "/api/v1/health",
    operation_id="get_health",
    response_model=Health | HealthSummary,
    responses=error_responses(401),
)
async def get_health(request: Request, ctx: Context) -> Health | HealthSummary:
    """200 whenever the process serves; ``status`` is ``degraded`` when a part or camera is not working.

    The details (``degraded``, ``cameras``, ``uptime_s``) need the token when one is configured; without
    it the answer is ``{"status"}`` alone.
    """
    cameras = {cam.info.id: cam.state.value for cam in ctx.hub.cameras()}
    degraded = dict(ctx.hub.degraded)
    for cam in ctx.hub.cameras():
        if cam.state in _BAD_STATES:
            status = cam.status.latest
            degraded[f"camera:{cam.info.id}"] = f"{cam.state.value}" + (
                f": {status.detail}" if status and status.detail else ""
            )
    status_value: Literal["ok", "degraded"] = "degraded" if degraded else "ok"
    if not token_ok(ctx.token, request):
        return HealthSummary(status=status_value)
    return Health(
        status=status_value,
        degraded=degraded,
        cameras=cameras,
        outputs=dict(ctx.hub.outputs),
        uptime_s=round(time.time() - ctx.started, 3),
    )
