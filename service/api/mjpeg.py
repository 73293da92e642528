"""JPEG of the latest annotated frame, encoded once per new frame index and shared by all requests."""

from __future__ import annotations

import asyncio

import cv2

from service.hub import CameraHub

BOUNDARY = "occupancyframe"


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
