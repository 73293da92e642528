"""HLS: ``GET .../{id}/hls/index.m3u8``, ``.../hls/init-{epoch}.mp4``, ``.../hls/seg-{n}.m4s`` and
the Low-Latency HLS partial segments ``.../hls/part-{n}.{i}.m4s``.

The playlist is a live sliding window (no ``EXT-X-ENDLIST``) of fMP4 segments cut at keyframes
(:mod:`service.api.hls`); with ``hls.part_s`` > 0 it also lists partial segments and answers
blocking reloads (``?_HLS_msn=N&_HLS_part=M`` waits until segment N has part M). The token is checked as on every route (``Authorization: Bearer`` or
``?token=``); a ``?token=`` on the playlist request is carried into the URIs it lists, because
native players (Safari, smart TVs) cannot set headers.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, TypeVar

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from service.api.deps import Camera, Context
from service.api.errors import ApiError
from service.api.hls import INIT_TYPE, PLAYLIST_TYPE, SEGMENT_TYPE, HlsSegmenter
from service.api.schemas import error_responses

router = APIRouter(prefix="/api/v1/cameras", tags=["media"])
_Route = TypeVar("_Route", bound=Callable[..., Any])

FIRST_SEGMENT_GRACE_S = 10.0
"""The first playlist request of a camera waits this long (plus two segment lengths) for a segment."""


def _segmenter(cam: Camera, ctx: Context) -> HlsSegmenter:
    if not ctx.hls_config.enabled:
        raise ApiError(404, "hls_disabled", "HLS is off (hls.enabled in the config)")
    return ctx.hls(cam)


def _kept(data: bytes | None, what: str, media_type: str) -> Response:
    """``data`` as a cacheable media response; 404 ``segment_gone`` when it is not (or no longer) kept."""
    if data is None:
        raise ApiError(404, "segment_gone", f"{what} is not (or no longer) in the playlist")
    return Response(data, media_type=media_type, headers={"Cache-Control": "max-age=60"})


def _media_get(path: str, operation_id: str, media_type: str, description: str) -> Callable[[_Route], _Route]:
    """``GET`` of one HLS media file (init, segment or part), with the camera routes' error responses."""
    return router.get(
        path,
        operation_id=operation_id,
        response_class=Response,
        responses={
            **error_responses(401, 404, 422),
            200: {"content": {media_type: {}}, "description": description},
        },
    )


@router.get(
    "/{camera_id}/hls/index.m3u8",
    operation_id="get_hls_playlist",
    response_class=Response,
    responses={
        **error_responses(400, 401, 404, 422, 503),
        200: {"content": {PLAYLIST_TYPE: {}}, "description": "The live media playlist (fMP4 segments)."},
    },
)
async def get_hls_playlist(
    cam: Camera,
    ctx: Context,
    request: Request,
    hls_msn: Annotated[
        int | None, Query(alias="_HLS_msn", ge=0, description="LL-HLS: wait until this segment is listed.")
    ] = None,
    hls_part: Annotated[
        int | None, Query(alias="_HLS_part", ge=0, description="LL-HLS: ... with this part (needs _HLS_msn).")
    ] = None,
) -> Response:
    """The camera's live HLS media playlist: the last ``hls.playlist_segments`` segments.

    Segments are at least ``hls.segment_s`` long and end at a keyframe; with ``hls.part_s`` > 0 the
    playlist lists partial segments too and a request with ``_HLS_msn`` (and ``_HLS_part``) waits
    until that segment (part) is there (400 when it is more than two segments ahead, 503 when it
    does not come within three target durations). The first request for a camera starts cutting
    segments and waits for the first one (503 ``no_segment_yet`` with ``Retry-After`` when none comes
    in time); cutting stops after ``hls.idle_stop_s`` without requests.
    """
    segmenter = _segmenter(cam, ctx)
    if not segmenter.listed:
        timeout = FIRST_SEGMENT_GRACE_S + 2 * ctx.hls_config.segment_s
        if not await segmenter.wait_for_segments(1, timeout):
            raise ApiError(
                503, "no_segment_yet", "the camera has not produced a segment yet", {"Retry-After": "1"}
            )
    if hls_part is not None and hls_msn is None:
        raise ApiError(400, "invalid_request", "_HLS_part needs _HLS_msn")
    if hls_msn is not None and segmenter.low_latency:
        if hls_msn > segmenter.next_sequence + 2:
            raise ApiError(400, "invalid_request", f"_HLS_msn {hls_msn} is too far ahead of the live edge")
        wait = 3.0 * segmenter.target_duration + ctx.hls_config.segment_s

        def ready() -> bool:
            return segmenter.has(hls_msn, hls_part)

        if not await segmenter.wait_until(ready, wait):
            raise ApiError(
                503, "no_segment_yet", "the requested part did not come in time", {"Retry-After": "1"}
            )
    token = request.query_params.get("token") if ctx.token is not None else None
    return Response(
        segmenter.playlist(token), media_type=PLAYLIST_TYPE, headers={"Cache-Control": "no-cache"}
    )


@_media_get(
    "/{camera_id}/hls/part-{sequence}.{index}.m4s",
    "get_hls_part",
    SEGMENT_TYPE,
    "One LL-HLS partial segment.",
)
async def get_hls_part(cam: Camera, ctx: Context, sequence: int, index: int) -> Response:
    """Partial segment ``index`` of segment ``sequence`` (LL-HLS).

    A part announced by ``EXT-X-PRELOAD-HINT`` and not cut yet is waited for (about ``hls.part_s``);
    404 ``segment_gone`` when it is no longer kept, or its segment ended with fewer parts.
    """
    segmenter = _segmenter(cam, ctx)
    part = segmenter.part(sequence, index)
    if part is None and segmenter.next_sequence <= sequence <= segmenter.next_sequence + 1:

        def ready() -> bool:  # cut, or its segment ended without it
            return segmenter.part(sequence, index) is not None or sequence < segmenter.next_sequence

        await segmenter.wait_until(ready, 3.0 * segmenter.target_duration)
        part = segmenter.part(sequence, index)
    return _kept(None if part is None else part.data, f"part {sequence}.{index}", SEGMENT_TYPE)


@_media_get(
    "/{camera_id}/hls/init-{epoch}.mp4", "get_hls_init", INIT_TYPE, "ftyp+moov of the segments of this epoch."
)
async def get_hls_init(cam: Camera, ctx: Context, epoch: int) -> Response:
    """The init segment (``EXT-X-MAP``) for the segments of ``epoch`` (a new one per SPS/PPS)."""
    return _kept(_segmenter(cam, ctx).init(epoch), f"init segment {epoch}", INIT_TYPE)


@_media_get(
    "/{camera_id}/hls/seg-{sequence}.m4s",
    "get_hls_segment",
    SEGMENT_TYPE,
    "One media segment (moof+mdat per frame).",
)
async def get_hls_segment(cam: Camera, ctx: Context, sequence: int) -> Response:
    """Media segment ``sequence`` (its ``EXT-X-MEDIA-SEQUENCE`` number); 404 once it left the window."""
    seg = _segmenter(cam, ctx).segment(sequence)
    return _kept(None if seg is None else seg.data, f"segment {sequence}", SEGMENT_TYPE)
