"""``GET /metrics``: Prometheus text exposition of this app's registry."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.api.deps import Context
from service.api.schemas import media_responses

router = APIRouter(tags=["metrics"])


@router.get(
    "/metrics",
    operation_id="get_metrics",
    response_class=Response,
    responses=media_responses("text/plain", "Prometheus text format.", 401),
)
async def get_metrics(ctx: Context) -> Response:
    """Per camera frame rate, detection rate, latency histogram, count, reconnects, drops, clients."""
    return Response(generate_latest(ctx.metrics.registry), media_type=CONTENT_TYPE_LATEST)
