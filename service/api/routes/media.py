"""``GET .../snapshot.jpg`` and ``GET .../stream.mjpeg`` (multipart/x-mixed-replace, for clients without MSE)."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import Response, StreamingResponse

from service.api.context import ApiContext
from service.api.deps import Camera, Context
from service.api.errors import ApiError
from service.api.mjpeg import MEDIA_TYPE, JpegCache, MjpegResponse, multipart_part
from service.api.schemas import media_responses

router = APIRouter(prefix="/api/v1/cameras", tags=["media"])

MAX_MJPEG_FPS = 15.0


def _no_frame() -> ApiError:
    return ApiError(503, "no_frame_yet", "the camera has not produced a frame yet")


@router.get(
    "/{camera_id}/snapshot.jpg",
    operation_id="get_snapshot",
    response_class=Response,
    responses=media_responses("image/jpeg", "The latest annotated frame.", 401, 404, 422, 503),
)
async def get_snapshot(cam: Camera, ctx: Context) -> Response:
    """The latest annotated frame as JPEG (encoded once per new frame, shared by all requests)."""
    got = await ctx.jpeg(cam).get()
    if got is None:
        raise _no_frame()
    index, data = got
    return Response(
        data, media_type="image/jpeg", headers={"Cache-Control": "no-store", "X-Frame-Index": str(index)}
    )


async def _parts(ctx: ApiContext, cache: JpegCache, fps: float, frames: int) -> AsyncIterator[bytes]:
    """One multipart part per new frame, at most ``fps`` a second, until ``frames`` or the service stops."""
    last, sent = -1, 0
    period = 1.0 / fps
    assert ctx.stopping is not None
    while not ctx.stopping.is_set() and (frames == 0 or sent < frames):
        got = await cache.get()
        if got is not None and got[0] != last:
            last = got[0]
            yield multipart_part(got[1])
            sent += 1
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(ctx.stopping.wait(), period)


@router.get(
    "/{camera_id}/stream.mjpeg",
    operation_id="get_mjpeg_stream",
    response_class=StreamingResponse,
    responses=media_responses(
        MEDIA_TYPE, "JPEG parts, one per new frame, at most `fps` per second.", 401, 404, 422, 503
    ),
)
async def get_mjpeg_stream(
    cam: Camera,
    ctx: Context,
    fps: Annotated[float, Query(gt=0, le=MAX_MJPEG_FPS, description="Most frames per second.")] = 5.0,
    frames: Annotated[
        int, Query(ge=0, le=1_000_000, description="Stop after this many frames (0: never).")
    ] = 0,
) -> StreamingResponse:
    """The annotated frames as Motion JPEG, a fallback for browsers without Media Source Extensions.

    At most ``http.max_video_clients`` at once (503 ``too_many_clients`` with ``Retry-After`` past it;
    the slot is taken before the 200 goes out); a client that takes no data for
    ``http.client_send_timeout_s`` is dropped and its slot freed.
    """
    cache = ctx.jpeg(cam)
    if cam.latest_frame is None:
        raise _no_frame()
    return MjpegResponse(
        _parts(ctx, cache, fps, frames),
        slots=ctx.slots["mjpeg"],
        camera=cam.info.id,
        send_timeout=ctx.config.client_send_timeout_s,
        headers={"Cache-Control": "no-store"},
    )
