"""WebSockets: ``.../{id}/events`` (JSON texts) and ``.../{id}/video`` (fMP4 for Media Source Extensions).

Admission, in order: a ``Host`` or ``Origin`` that :mod:`service.api.hosts` refuses is refused at the
handshake (HTTP 421/403 with a JSON reason; the browser sees close code 1006); then the socket is
accepted and closed at once with
1008 "unauthorized" for a missing/wrong token, 4404 for an unknown camera, 1013 when the client cap
of the kind (``max_video_clients``, ``max_event_clients``) is reached: the slot is reserved before
the accept, so the cap holds however many handshakes arrive at once. On shutdown every stream is
closed with 1012 "service restart".

Every send has a deadline (``client_send_timeout_s``): a client that stops reading fills its socket
buffers (bounded: the transport's 64 KiB high-water mark, then the kernel's), the send waits, and
past the deadline the stream ends and its slot is freed at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable

from fastapi import APIRouter, WebSocket

from service.api.auth import token_ok
from service.api.context import ApiContext
from service.api.fanout import EventsClient, SendQueue, VideoClient
from service.api.slots import Slot
from service.hub import CameraHub

log = logging.getLogger(__name__)

router = APIRouter(prefix="/api/v1/cameras")

CLOSE_SERVICE_RESTART = 1012
CLOSE_POLICY = 1008
CLOSE_TRY_AGAIN = 1013
CLOSE_UNKNOWN_CAMERA = 4404


async def _admit(ws: WebSocket, camera_id: str) -> tuple[ApiContext, CameraHub] | None:
    ctx: ApiContext = ws.app.state.api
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


_NOUN = {"video": "video", "events": "event"}


async def _open(ws: WebSocket, camera_id: str, kind: str) -> tuple[ApiContext, CameraHub, Slot] | None:
    """Admit the client (:func:`_admit`) and take its ``kind`` slot (:func:`_reserve`); ``None``
    when it was refused (the socket is closed with the reason)."""
    admitted = await _admit(ws, camera_id)
    if admitted is None:
        return None
    ctx, cam = admitted
    slot = await _reserve(ws, ctx, cam, kind)
    return None if slot is None else (ctx, cam, slot)


async def _reserve(ws: WebSocket, ctx: ApiContext, cam: CameraHub, kind: str) -> Slot | None:
    """Take a ``kind`` slot for ``cam``, then accept; over the cap: accept and close with 1013."""
    pool = ctx.slots[kind]
    slot = pool.try_acquire(cam.info.id)  # no await between the check and the take
    try:
        await ws.accept()
        if slot is None:
            limit = pool.limit
            await ws.close(
                code=CLOSE_TRY_AGAIN,
                reason=f"too many {_NOUN[kind]} clients (limit {limit}); try again later",
            )
    except BaseException:
        if slot is not None:
            slot.release()
        raise
    return slot


class _SendStuck(Exception):
    """A send to the client made no progress within ``client_send_timeout_s``."""


async def _pump(
    ws: WebSocket, ctx: ApiContext, slot: Slot, queue: SendQueue, sent: Callable[[object], None]
) -> None:
    """Send the queue's messages until the client leaves, stops reading, or the service stops."""
    timeout = ctx.config.client_send_timeout_s

    async def send_loop() -> None:
        while True:
            message, tag = await queue.get()
            try:
                async with asyncio.timeout(timeout):
                    if isinstance(message, bytes):
                        await ws.send_bytes(message)
                    else:
                        await ws.send_text(message)
            except TimeoutError:
                raise _SendStuck from None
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
    if sender in done and not sender.cancelled() and isinstance(sender.exception(), _SendStuck):
        # Nothing more can be written (a close frame neither): leave, which frees the slot now;
        # uvicorn closes the transport, and the kernel (TCP_USER_TIMEOUT) drops the connection.
        slot.dropped()
        log.info(
            "%s client of camera %s dropped: a send made no progress for %.1f s",
            slot.kind,
            slot.camera,
            timeout,
        )
    elif stop in done:
        with contextlib.suppress(Exception):
            async with asyncio.timeout(timeout):
                await ws.close(code=CLOSE_SERVICE_RESTART, reason="service restart")


@router.websocket("/{camera_id}/events")
async def events_socket(ws: WebSocket, camera_id: str, detections: bool = True) -> None:
    """JSON text messages: ``status`` and ``count`` (with ``detections`` unless ``?detections=false``)."""
    opened = await _open(ws, camera_id, "events")
    if opened is None:
        return
    ctx, cam, slot = opened
    with slot:
        client = EventsClient(detections)
        fan = ctx.events(cam)
        fan.add(client)
        try:
            await _pump(ws, ctx, slot, client.queue, lambda _: None)
        finally:
            fan.remove(client)


@router.websocket("/{camera_id}/video")
async def video_socket(ws: WebSocket, camera_id: str) -> None:
    """A text ``init`` message, the binary init segment, then one binary moof+mdat per frame."""
    opened = await _open(ws, camera_id, "video")
    if opened is None:
        return
    ctx, cam, slot = opened
    with slot:
        client = VideoClient(ctx.video_queue_items, ctx.video_queue_bytes)
        fan = ctx.video(cam)
        fan.add(client)
        try:
            await _pump(ws, ctx, slot, client.queue, client.sent)
        finally:
            fan.remove(client)
