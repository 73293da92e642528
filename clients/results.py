"""Typed results of the occupancy API (HTTP and Zenoh) and the client's one error type.

Everything here parses the JSON documents of ``docs/API.md`` without the daemon's code. Times are
seconds since the Unix epoch (float, UTC); boxes are ``(cx, cy, w, h, degrees clockwise)`` in pixels
of the camera's original frame.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Self


class ClientError(Exception):
    """A request failed. ``status`` is the HTTP status, the WebSocket close code, or 0 for no answer.

    ``reason`` is the API's error code (``"unauthorized"``, ``"unknown_camera"`` ...) or a short
    description; ``detail`` is the server's explanation when it sent one.
    """

    def __init__(self, status: int, reason: str, detail: str = "") -> None:
        self.status = status
        self.reason = reason
        self.detail = detail
        text = f"{status} {reason}" if status else reason
        super().__init__(f"{text}: {detail}" if detail else text)

    @property
    def unauthorized(self) -> bool:
        """True for HTTP 401 and for the WebSocket close code 1008."""
        return self.status in (401, 1008)

    @classmethod
    def from_reply(cls, status: int, text: str, reason: str, detail: str) -> ClientError:
        """An error reply's body (HTTP or Zenoh): its JSON ``{"error", "detail"}`` when it is such an
        object, else ``reason`` and ``detail`` as given."""
        try:
            doc = json.loads(text)
        except ValueError:
            doc = None
        if isinstance(doc, dict):
            return cls(status, str(doc.get("error", reason)), str(doc.get("detail", "")))
        return cls(status, reason, detail)


class Closable:
    """``with`` support for the client's objects: the block's end calls ``close()``."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def parse_time(value: Any) -> float | None:
    """``"2026-01-01T12:00:00.250Z"`` / epoch number / None -> epoch seconds (or None)."""
    if value is None:
        return None
    if isinstance(value, int | float):
        return float(value)
    text = str(value).strip()
    try:
        return float(text)
    except ValueError:
        pass
    parsed = datetime.fromisoformat(text.replace("Z", "+00:00"))
    if parsed.tzinfo is None:
        parsed = parsed.replace(tzinfo=UTC)
    return parsed.timestamp()


def time_param(value: datetime | float | str | None) -> str | None:
    """A ``since``/``until`` argument -> the query string form (ISO 8601 UTC or epoch seconds)."""
    if value is None:
        return None
    if isinstance(value, datetime):
        moment = value if value.tzinfo is not None else value.replace(tzinfo=UTC)
        return moment.astimezone(UTC).isoformat().replace("+00:00", "Z")
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise ValueError(f"time {value!r} is not finite")
        return repr(float(value))
    return str(value)


def _opt_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _opt_int(value: Any) -> int | None:
    return None if value is None else int(value)


@dataclass(frozen=True, slots=True)
class VideoInfo:
    """What a viewer needs to set up decoding: RFC 6381 ``codec`` and the MSE ``mime`` type."""

    width: int
    height: int
    fps: float
    codec: str
    mime: str = ""

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> VideoInfo:
        return cls(
            width=int(doc["width"]),
            height=int(doc["height"]),
            fps=float(doc.get("fps") or 0.0),
            codec=str(doc.get("codec", "")),
            mime=str(doc.get("mime", "")),
        )


@dataclass(frozen=True, slots=True)
class Count:
    """One camera's latest count; the number fields are None before the first detection pass."""

    camera: str
    count: int | None
    smoothed: float | None
    timestamp: float | None
    frame: int | None

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Count:
        return cls(
            camera=str(doc["camera"]),
            count=_opt_int(doc.get("count")),
            smoothed=_opt_float(doc.get("smoothed")),
            timestamp=parse_time(doc.get("timestamp")),
            frame=_opt_int(doc.get("frame")),
        )


@dataclass(frozen=True, slots=True)
class Camera:
    """A camera as ``GET /api/v1/cameras`` lists it, with its latest count."""

    id: str
    name: str
    state: str
    fps: float
    detect_hz: float
    count: int | None
    smoothed: float | None
    timestamp: float | None
    video: VideoInfo | None = None
    tags: tuple[str, ...] = ()

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Camera:
        video = doc.get("video")
        return cls(
            id=str(doc["id"]),
            name=str(doc.get("name") or doc["id"]),
            state=str(doc.get("state", "")),
            fps=float(doc.get("fps") or 0.0),
            detect_hz=float(doc.get("detect_hz") or 0.0),
            count=_opt_int(doc.get("count")),
            smoothed=_opt_float(doc.get("smoothed")),
            timestamp=parse_time(doc.get("timestamp")),
            video=VideoInfo.from_json(video) if isinstance(video, dict) else None,
            tags=tuple(str(t) for t in doc.get("tags") or ()),
        )


@dataclass(frozen=True, slots=True)
class Detection:
    """One person: ``box`` is ``(cx, cy, w, h, degrees clockwise)`` in original pixels."""

    box: tuple[float, float, float, float, float]
    score: float

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Detection:
        cx, cy, w, h, deg = (float(v) for v in doc["bbox"])
        return cls((cx, cy, w, h, deg), float(doc["score"]))


@dataclass(frozen=True, slots=True)
class Detections:
    """The boxes of one detection pass."""

    camera: str
    timestamp: float | None
    frame: int | None
    detections: tuple[Detection, ...]

    @property
    def count(self) -> int:
        return len(self.detections)

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Detections:
        return cls(
            camera=str(doc["camera"]),
            timestamp=parse_time(doc.get("timestamp")),
            frame=_opt_int(doc.get("frame")),
            detections=tuple(Detection.from_json(d) for d in doc.get("detections") or ()),
        )


@dataclass(frozen=True, slots=True)
class HistoryPoint:
    """One bucket: ``t`` is its first second (epoch), ``count`` the mean raw count in it."""

    t: float
    count: float
    smoothed: float
    minimum: int
    maximum: int
    samples: int

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> HistoryPoint:
        t = doc.get("t")
        return cls(
            t=float(t) if t is not None else float(parse_time(doc["start"]) or 0.0),
            count=float(doc["count"]),
            smoothed=float(doc.get("smoothed", doc["count"])),
            minimum=int(doc.get("min", doc["count"])),
            maximum=int(doc.get("max", doc["count"])),
            samples=int(doc.get("samples", 1)),
        )


@dataclass(frozen=True, slots=True)
class History:
    """A count time series for ``since <= t < until``; ``step`` None means raw rows."""

    camera: str
    since: float
    until: float
    step: float | None
    points: tuple[HistoryPoint, ...]

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> History:
        step = doc.get("step")
        return cls(
            camera=str(doc["camera"]),
            since=float(parse_time(doc["since"]) or 0.0),
            until=float(parse_time(doc["until"]) or 0.0),
            step=None if step is None else float(step),
            points=tuple(HistoryPoint.from_json(p) for p in doc.get("points") or ()),
        )


@dataclass(frozen=True, slots=True)
class CountEvent:
    """A ``count`` message of the events WebSocket (or a Zenoh count sample)."""

    camera: str
    count: int
    smoothed: float
    timestamp: float | None
    frame: int | None
    latency_ms: float | None = None
    detections: tuple[Detection, ...] = ()


@dataclass(frozen=True, slots=True)
class StatusEvent:
    """A camera state change: ``state`` is starting, streaming, stalled, reconnecting, failed, stopped."""

    camera: str
    state: str
    timestamp: float | None
    detail: str = ""
    reconnects: int = 0


Event = CountEvent | StatusEvent


def parse_count_event(doc: dict[str, Any]) -> CountEvent:
    return CountEvent(
        camera=str(doc["camera"]),
        count=int(doc["count"]),
        smoothed=float(doc.get("smoothed", doc["count"])),
        timestamp=parse_time(doc.get("timestamp")),
        frame=_opt_int(doc.get("frame")),
        latency_ms=_opt_float(doc.get("latency_ms")),
        detections=tuple(Detection.from_json(d) for d in doc.get("detections") or ()),
    )


def parse_status_event(doc: dict[str, Any]) -> StatusEvent:
    return StatusEvent(
        camera=str(doc["camera"]),
        state=str(doc["state"]),
        timestamp=parse_time(doc.get("timestamp")),
        detail=str(doc.get("detail", "")),
        reconnects=int(doc.get("reconnects", 0)),
    )


def parse_event(doc: dict[str, Any]) -> Event | None:
    """An events-WebSocket message -> a typed event; None for a type this client does not know."""
    kind = doc.get("type")
    if kind == "count":
        return parse_count_event(doc)
    if kind == "status":
        return parse_status_event(doc)
    return None


@dataclass(frozen=True, slots=True)
class VideoSample:
    """One H.264 access unit from Zenoh: Annex-B ``data``, ``pts`` in 1/90000 s, keyframe flag.

    A keyframe carries SPS and PPS before its slices; a gap in ``sequence`` means samples were lost.
    """

    camera: str
    data: bytes
    pts: int
    keyframe: bool
    sequence: int
    timestamp: float
