"""WebSockets: ``.../{id}/events`` (JSON texts) and ``.../{id}/video`` (fMP4 for Media Source Extensions).

Admission, in order: a cross-origin ``Origin`` not in ``cors_origins`` is refused at the handshake
(HTTP 403; the browser sees close code 1006); then the socket is accepted and closed at once with
1008 "unauthorized" for a missing/wrong token, 4404 for an unknown camera, 1013 when the video client
cap is reached. On shutdown every stream is closed with 1012 "service restart".
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

from fastapi import APIRouter, WebSocket

from service.api.auth import origin_allowed, token_ok
from service.api.context import ApiContext
from service.api.fanout import EventsClient, SendQueue, VideoClient
from service.hub import CameraHub

router = APIRouter(prefix="/api/v1/cameras")

CLOSE_SERVICE_RESTART = 1012
CLOSE_POLICY = 1008
CLOSE_TRY_AGAIN = 1013
CLOSE_UNKNOWN_CAMERA = 4404


async def _admit(ws: WebSocket, camera_id: str) -> tuple[ApiContext, CameraHub] | None:
    ctx: ApiContext = ws.app.state.api
    if not origin_allowed(ws, ctx.config.cors_origins):
        await ws.close(code=CLOSE_POLICY, reason="origin not allowed")  # before accept: HTTP 403
        return None
    if ctx.stopping is not None and ctx.stopping.is_set():
        await ws.accept()
        await ws.close(code=CLOSE_SERVICE_RESTART, reason="service restart")
        return None
    if not token_ok(ctx.token, ws):
        await ws.accept()
        await ws.close(code=CLOSE_POLICY, reason="unauthorized: missing or wrong token")
        return None
    cam = ctx.hub.get(camera_id)
    if cam is None:
        await ws.accept()
        await ws.close(code=CLOSE_UNKNOWN_CAMERA, reason=f"unknown camera {camera_id[:64]!r}")
        return None
    return ctx, cam


async def _pump(ws: WebSocket, ctx: ApiContext, queue: SendQueue, sent: Callable[[object], None]) -> None:
    """Send the queue's messages until the client leaves or the service stops."""

    async def send_loop() -> None:
        while True:
            message, tag = await queue.get()
            if isinstance(message, bytes):
                await ws.send_bytes(message)
            else:
                await ws.send_text(message)
            sent(tag)

    async def receive_loop() -> None:  # client messages are ignored; this notices the disconnect
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                return

    assert ctx.stopping is not None
    sender = asyncio.create_task(send_loop())
    receiver = asyncio.create_task(receive_loop())
    stop = asyncio.create_task(ctx.stopping.wait())
    done, pending = await asyncio.wait({sender, receiver, stop}, return_when=asyncio.FIRST_COMPLETED)
    for task in pending:
        task.cancel()
    await asyncio.gather(*pending, return_exceptions=True)
    for task in done:
        if not task.cancelled():
            task.exception()  # a send to a client that has gone: nothing more to do
    if stop in done:
        with contextlib.suppress(Exception):
            await ws.close(code=CLOSE_SERVICE_RESTART, reason="service restart")


@router.websocket("/{camera_id}/events")
async def events_socket(ws: WebSocket, camera_id: str, detections: bool = True) -> None:
    """JSON text messages: ``status`` and ``count`` (with ``detections`` unless ``?detections=false``)."""
    admitted = await _admit(ws, camera_id)
    if admitted is None:
        return
    ctx, cam = admitted
    await ws.accept()
    client = EventsClient(detections)
    fan = ctx.events(cam)
    key = (cam.info.id, "events")
    fan.add(client)
    ctx.clients.now[key] += 1
    try:
        await _pump(ws, ctx, client.queue, lambda _: None)
    finally:
        ctx.clients.now[key] -= 1
        fan.remove(client)


@router.websocket("/{camera_id}/video")
async def video_socket(ws: WebSocket, camera_id: str) -> None:
    """A text ``init`` message, the binary init segment, then one binary moof+mdat per frame."""
    admitted = await _admit(ws, camera_id)
    if admitted is None:
        return
    ctx, cam = admitted
    await ws.accept()
    limit = ctx.config.max_video_clients
    if ctx.video_clients >= limit:
        await ws.close(
            code=CLOSE_TRY_AGAIN, reason=f"too many video clients (limit {limit}); try again later"
        )
        return
    key = (cam.info.id, "video")
    ctx.clients.now[key] += 1
    client = VideoClient(ctx.video_queue_items, ctx.video_queue_bytes)
    fan = ctx.video(cam)
    fan.add(client)
    try:
        await _pump(ws, ctx, client.queue, client.sent)
    finally:
        ctx.clients.now[key] -= 1
        fan.remove(client)
