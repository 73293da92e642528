"""JPEG of the latest annotated frame, encoded once per new frame index and shared by all requests;
:class:`MjpegResponse`, the capped ``multipart/x-mixed-replace`` stream with a deadline on each write."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator

import cv2
from starlette.responses import StreamingResponse
from starlette.types import Message, Receive, Scope, Send

from service.api.errors import error_response
from service.api.slots import ClientSlots
from service.hub import CameraHub

log = logging.getLogger(__name__)

BOUNDARY = "occupancyframe"
MEDIA_TYPE = f"multipart/x-mixed-replace; boundary={BOUNDARY}"
RETRY_AFTER_S = 5


class JpegCache:
    """The latest frame of one camera as JPEG bytes; at most one encode per frame index."""

    def __init__(self, camera: CameraHub, quality: int) -> None:
        self.camera = camera
        self.quality = quality
        self.index = -1
        self.data: bytes | None = None
        self.encodes = 0
        self._lock = asyncio.Lock()

    async def get(self) -> tuple[int, bytes] | None:
        """``(frame index, JPEG bytes)`` of the latest frame, or ``None`` before the first frame."""
        frame, index = self.camera.latest_frame, self.camera.latest_frame_index
        if frame is None:
            return None
        if index == self.index and self.data is not None:
            return self.index, self.data
        async with self._lock:
            frame, index = self.camera.latest_frame, self.camera.latest_frame_index
            if frame is not None and (index != self.index or self.data is None):
                loop = asyncio.get_running_loop()
                data = await loop.run_in_executor(None, self._encode, frame)
                self.index, self.data = index, data
                self.encodes += 1
        assert self.data is not None
        return self.index, self.data

    def _encode(self, frame: object) -> bytes:
        ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self.quality])  # type: ignore[call-overload]
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return bytes(buf)


def multipart_part(jpeg: bytes) -> bytes:
    head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n".encode()
    return head + jpeg + b"\r\n"


class _SendStuck(Exception):
    """A write to the client made no progress within the send timeout."""


class MjpegResponse(StreamingResponse):
    """``parts`` as a Motion JPEG stream, holding one ``slots`` slot while it runs.

    The slot is taken when the response starts, before the status line goes out, in one step with
    the cap check (503 ``too_many_clients`` with ``Retry-After`` past it), and freed when the stream
    ends however it ends. Each write may wait at most ``send_timeout`` seconds for the client to
    take data (the transport buffers at most its 64 KiB high-water mark); past that the stream
    stops and the slot is freed: a client that stops reading costs its slot for seconds.
    """

    def __init__(
        self,
        parts: AsyncIterator[bytes],
        *,
        slots: ClientSlots,
        camera: str,
        send_timeout: float,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(parts, media_type=MEDIA_TYPE, headers=headers)
        self._parts = parts
        self.slots, self.camera, self.send_timeout = slots, camera, send_timeout
        self._stuck = False

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        slot = self.slots.try_acquire(self.camera)  # no await between the check and the take
        try:
            if slot is None:
                limit = self.slots.limit
                busy = error_response(
                    503,
                    "too_many_clients",
                    f"too many MJPEG clients (limit {limit}); try again later",
                    {"Retry-After": str(RETRY_AFTER_S)},
                )
                await busy(scope, receive, send)
                return
            with slot:
                await super().__call__(scope, receive, send)
                if self._stuck:
                    slot.dropped()
                    log.info(
                        "mjpeg client of camera %s dropped: a write made no progress for %.1f s",
                        self.camera,
                        self.send_timeout,
                    )
        finally:
            aclose = getattr(self._parts, "aclose", None)
            if aclose is not None:
                await aclose()

    async def stream_response(self, send: Send) -> None:
        """Starlette's streaming, each ``send`` bounded by ``send_timeout``; a stuck one ends it."""
        timeout = self.send_timeout

        async def bounded(message: Message) -> None:
            try:
                async with asyncio.timeout(timeout):
                    await send(message)
            except TimeoutError:
                raise _SendStuck from None

        try:
            await super().stream_response(bounded)
        except _SendStuck:
            # Nothing more can be written: return (uvicorn then closes the transport; the kernel's
            # TCP_USER_TIMEOUT drops the connection) and let ``__call__`` free the slot.
            self._stuck = True
