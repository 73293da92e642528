"""Response and error models of the HTTP API (they make ``/openapi.json``; examples included)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ErrorBody(Model):
    """Every error answer (4xx, 5xx)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"error": "unknown_camera", "detail": "no camera with id 'x'"}]},
    )
    error: str = Field(description="Stable machine-readable code, e.g. unknown_camera, unauthorized.")
    detail: str = Field(description="What is wrong, for people.")


class Health(Model):
    """Liveness: 200 whenever the process serves; ``status`` says whether parts are degraded."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "status": "degraded",
                    "degraded": {"store": "disk full"},
                    "cameras": {"cam0": "streaming", "cam1": "reconnecting"},
                    "uptime_s": 3600.5,
                }
            ]
        },
    )
    status: Literal["ok", "degraded"] = Field(
        description="ok, or degraded when a part or a camera is failing."
    )
    degraded: dict[str, str] = Field(description="Part or camera -> reason, for the parts not working fully.")
    cameras: dict[str, str] = Field(description="Camera id -> state (starting, streaming, stalled, ...).")
    uptime_s: float = Field(description="Seconds since the API started.")


class HealthSummary(Model):
    """Liveness for a caller without the token (when one is set): only whether all is well."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"status": "degraded"}]})
    status: Literal["ok", "degraded"] = Field(
        description="ok, or degraded when a part or a camera is failing (send the token for which)."
    )


class VideoInfo(Model):
    """What a Media Source Extensions player needs before it creates a SourceBuffer."""

    width: int = Field(description="Frame width in pixels.")
    height: int = Field(description="Frame height in pixels.")
    fps: float = Field(description="Nominal frame rate.")
    codec: str = Field(description="RFC 6381 codec string, e.g. avc1.64001f.")
    mime: str = Field(description='MSE type, e.g. video/mp4; codecs="avc1.64001f".')


class CountDoc(Model):
    """The latest count of one camera; the fields are null before its first detection pass."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "v": 1,
                    "camera": "cam0",
                    "count": 3,
                    "smoothed": 3.0,
                    "timestamp": "2026-01-01T12:00:00.250Z",
                    "frame": 1234,
                }
            ]
        },
    )
    v: int = Field(1, description="Document schema version.")
    camera: str = Field(description="Camera id.")
    count: int | None = Field(description="People counted in the frame (boxes left after ONMS in the ROI).")
    smoothed: float | None = Field(description="Median of the last few counts.")
    timestamp: str | None = Field(description="ISO 8601 UTC time of the result.")
    frame: int | None = Field(description="Source frame index the count belongs to.")


class CameraSummary(Model):
    """One configured camera with its live state and latest count."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "id": "cam0",
                    "name": "Lobby",
                    "source": "rtsp://10.0.0.5/stream1",
                    "state": "streaming",
                    "fps": 15.0,
                    "detect_hz": 4.8,
                    "count": 3,
                    "smoothed": 3.0,
                    "timestamp": "2026-01-01T12:00:00.250Z",
                    "frame": 1234,
                    "video": {
                        "width": 1024,
                        "height": 1024,
                        "fps": 15.0,
                        "codec": "avc1.64001f",
                        "mime": 'video/mp4; codecs="avc1.64001f"',
                    },
                    "tags": [],
                }
            ]
        },
    )
    id: str = Field(description="Camera id (used in URLs).")
    name: str = Field(description="Display name.")
    source: str = Field(description="Source URL without credentials.")
    state: str = Field(description="starting, streaming, stalled, reconnecting, failed or stopped.")
    fps: float = Field(description="Measured source frame rate (frames/s).")
    detect_hz: float = Field(description="Measured detection passes per second.")
    count: int | None = Field(description="Latest count (null before the first pass).")
    smoothed: float | None = Field(description="Latest smoothed count.")
    timestamp: str | None = Field(description="ISO 8601 UTC time of the latest count.")
    frame: int | None = Field(description="Frame index of the latest count.")
    video: VideoInfo | None = Field(
        description="The annotated stream's format (null until the encoder starts)."
    )
    tags: list[str] = Field(description="Free-form tags from the configuration.")


class DetectionDoc(Model):
    """One person: ``bbox`` is ``[cx, cy, w, h, degrees clockwise]`` in original pixels."""

    bbox: list[float] = Field(
        min_length=5, max_length=5, description="[cx, cy, w, h, angle in degrees clockwise]."
    )
    score: float = Field(description="Detector confidence in [0, 1].")


class DetectionsDoc(Model):
    """The latest boxes and scores of one camera (empty before the first pass)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "v": 1,
                    "camera": "cam0",
                    "timestamp": "2026-01-01T12:00:00.250Z",
                    "frame": 1234,
                    "count": 1,
                    "detections": [{"bbox": [512.0, 400.5, 60.0, 140.0, 35.0], "score": 0.91}],
                }
            ]
        },
    )
    v: int = Field(1, description="Document schema version.")
    camera: str = Field(description="Camera id.")
    timestamp: str | None = Field(description="ISO 8601 UTC time of the result.")
    frame: int | None = Field(description="Source frame index.")
    count: int | None = Field(description="Number of detections counted.")
    detections: list[DetectionDoc] = Field(description="Boxes after ONMS.")


class HistoryPointDoc(Model):
    """One bucket of the count history."""

    start: str = Field(description="ISO 8601 UTC start of the bucket.")
    t: float = Field(description="Start of the bucket in epoch seconds.")
    count: float = Field(description="Mean raw count in the bucket.")
    smoothed: float = Field(description="Mean smoothed count in the bucket.")
    min: int = Field(description="Smallest raw count in the bucket.")
    max: int = Field(description="Largest raw count in the bucket.")
    samples: int = Field(description="Rows in the bucket.")


class HistoryDoc(Model):
    """A camera's count time series over ``[since, until)``."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "camera": "cam0",
                    "since": "2026-01-01T11:00:00.000Z",
                    "until": "2026-01-01T12:00:00.000Z",
                    "step": 60.0,
                    "points": [
                        {
                            "start": "2026-01-01T11:00:00.000Z",
                            "t": 1767265200.0,
                            "count": 2.4,
                            "smoothed": 2.2,
                            "min": 1,
                            "max": 4,
                            "samples": 240,
                        }
                    ],
                }
            ]
        },
    )
    camera: str = Field(description="Camera id.")
    since: str = Field(description="Start of the window (ISO 8601 UTC, inclusive).")
    until: str = Field(description="End of the window (ISO 8601 UTC, exclusive).")
    step: float | None = Field(description="Seconds per bucket; null for raw rows.")
    points: list[HistoryPointDoc] = Field(description="Buckets in time order.")


def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries with :class:`ErrorBody` for each status."""
    text = {
        401: "Missing or wrong token.",
        404: "Unknown camera.",
        413: "Request body too large.",
        422: "Invalid parameters.",
        503: "Not available yet.",
    }
    return {s: {"model": ErrorBody, "description": text.get(s, "Error.")} for s in statuses}
