"""Response and error models of the HTTP API (they make ``/openapi.json``; examples included)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


def example(doc: dict[str, Any]) -> ConfigDict:
    """A response model's config: unknown fields refused, ``doc`` its example in ``/openapi.json``."""
    return ConfigDict(extra="forbid", json_schema_extra={"examples": [doc]})


# Fields several documents share, described once.
SchemaVersion = Annotated[int, Field(description="Document schema version.")]
CameraId = Annotated[str, Field(description="Camera id.")]
LatestCount = Annotated[
    int | None, Field(description="People counted in the frame (boxes left after ONMS in the ROI).")
]
LatestSmoothed = Annotated[float | None, Field(description="Median of the last few counts.")]
ResultTime = Annotated[str | None, Field(description="ISO 8601 UTC time of the result.")]
ResultFrame = Annotated[int | None, Field(description="Source frame index the result belongs to.")]
Carried = Annotated[
    bool,
    Field(
        description="The frame had not changed since the camera's last detection pass, so that pass's "
        "count stands (model.max_carry_s); false: this frame was detected (and before the first pass)."
    ),
]
CarriedAge = Annotated[
    float, Field(description="Seconds since the pass whose count is carried; 0 when not carried.")
]
Status = Literal["ok", "degraded"]

_LATEST = {"count": 3, "smoothed": 3.0, "timestamp": "2026-01-01T12:00:00.250Z", "frame": 1234}
_VIDEO = {
    "width": 1024,
    "height": 1024,
    "fps": 15.0,
    "codec": "avc1.64001f",
    "mime": 'video/mp4; codecs="avc1.64001f"',
}


class ErrorBody(Model):
    """Every error answer (4xx, 5xx)."""

    model_config = example({"error": "unknown_camera", "detail": "no camera with id 'x'"})
    error: str = Field(description="Stable machine-readable code, e.g. unknown_camera, unauthorized.")
    detail: str = Field(description="What is wrong, for people.")


class Health(Model):
    """Liveness: 200 whenever the process serves; ``status`` says whether parts are degraded."""

    model_config = example(
        {
            "status": "degraded",
            "degraded": {"store": "disk full"},
            "cameras": {"cam0": "streaming", "cam1": "reconnecting"},
            "outputs": {
                "hls": "on: /api/v1/cameras/{camera}/hls/index.m3u8",
                "rtsp": "off: not enabled (rtsp.enabled, or occupancy serve --rtsp HOST:PORT)",
                "mqtt": "on: mqtt://192.168.1.10:1883 (connected)",
            },
            "uptime_s": 3600.5,
        }
    )
    status: Status = Field(description="ok, or degraded when a part or a camera is failing.")
    degraded: dict[str, str] = Field(description="Part or camera -> reason, for the parts not working fully.")
    cameras: dict[str, str] = Field(description="Camera id -> state (starting, streaming, stalled, ...).")
    outputs: dict[str, str] = Field(
        default_factory=dict,
        description="Optional outputs (rtsp, hls, mqtt) -> 'on: <url>' (mqtt: with '(connected)' or "
        "'(not connected)') or 'off: <why>'.",
    )
    uptime_s: float = Field(description="Seconds since the API started.")


class HealthSummary(Model):
    """Liveness for a caller without the token (when one is set): only whether all is well."""

    model_config = example({"status": "degraded"})
    status: Status = Field(
        description="ok, or degraded when a part or a camera is failing (send the token for which)."
    )


class VideoInfo(Model):
    """What a Media Source Extensions player needs before it creates a SourceBuffer."""

    model_config = example(_VIDEO)
    width: int = Field(description="Frame width in pixels.")
    height: int = Field(description="Frame height in pixels.")
    fps: float = Field(description="Nominal frame rate.")
    codec: str = Field(description="RFC 6381 codec string, e.g. avc1.64001f.")
    mime: str = Field(description='MSE type, e.g. video/mp4; codecs="avc1.64001f".')


class AgreementDoc(Model):
    """SARM against the teacher on this camera (null figures before any frame was compared)."""

    ap50: float | None = Field(description="AP at IoU 0.5 of SARM's boxes, the teacher's as the truth.")
    count_error: float | None = Field(description="Mean absolute count difference per frame.")
    count_bias: float | None = Field(
        None,
        description="Mean signed count difference per frame, SARM minus teacher (the bar applies to it).",
    )
    frames: int = Field(description="Frames compared (held-back frames while learning, audits once proven).")


class CountingDoc(Model):
    """Which detector counts the camera and why (``model.detector: auto``: the lifecycle's phase)."""

    detector: Literal["teacher", "sarm"] = Field(description="The detector whose boxes are counted now.")
    phase: Literal["learning", "proven", "drifted"] = Field(
        description="learning: the teacher counts while SARM learns the camera; proven: SARM counts, audited "
        "by the teacher; drifted: the audits disagreed, the teacher counts and SARM learns again."
    )
    agreement: AgreementDoc
    since: str | None = Field(description="ISO 8601 UTC time the phase began.")
    reason: str = Field(description="One line: what counts and why.")


_COUNTING = {
    "detector": "sarm",
    "phase": "proven",
    "agreement": {"ap50": 0.93, "count_error": 0.2, "count_bias": 0.1, "frames": 30},
    "since": "2026-01-01T11:00:00.000Z",
    "reason": "counting with SARM, 0.93 agreement with the teacher over the last 30 checks",
}


class CountDoc(Model):
    """The latest count of one camera; the fields are null before its first detection pass."""

    model_config = example(
        {"v": 1, "camera": "cam0", **_LATEST, "carried": True, "carried_s": 1.2, "counting": _COUNTING}
    )
    v: SchemaVersion = 1
    camera: CameraId
    count: LatestCount
    smoothed: LatestSmoothed
    timestamp: ResultTime
    frame: ResultFrame
    carried: Carried = False
    carried_s: CarriedAge = 0.0
    counting: CountingDoc | None = Field(
        None, description="Which detector counts and why (null before start)."
    )


class CameraSummary(Model):
    """One configured camera with its live state and latest count (null before the first pass)."""

    model_config = example(
        {
            "id": "cam0",
            "name": "Lobby",
            "source": "rtsp://10.0.0.5/stream1",
            "state": "streaming",
            "fps": 15.0,
            "detect_hz": 4.8,
            **_LATEST,
            "video": _VIDEO,
            "tags": [],
            "counting": _COUNTING,
        }
    )
    id: str = Field(description="Camera id (used in URLs).")
    name: str = Field(description="Display name.")
    source: str = Field(description="Source URL without credentials.")
    state: str = Field(description="starting, streaming, stalled, reconnecting, failed or stopped.")
    fps: float = Field(description="Measured source frame rate (frames/s).")
    detect_hz: float = Field(description="Measured detection passes per second.")
    count: LatestCount
    smoothed: LatestSmoothed
    timestamp: ResultTime
    frame: ResultFrame
    video: VideoInfo | None = Field(
        description="The annotated stream's format (null until the encoder starts)."
    )
    tags: list[str] = Field(description="Free-form tags from the configuration.")
    counting: CountingDoc | None = Field(
        None, description="Which detector counts and why (null before start)."
    )


class DetectionDoc(Model):
    """One person: ``bbox`` is ``[cx, cy, w, h, degrees clockwise]`` in original pixels."""

    bbox: list[float] = Field(
        min_length=5, max_length=5, description="[cx, cy, w, h, angle in degrees clockwise]."
    )
    score: float = Field(description="Detector confidence in [0, 1].")
    track_id: int | None = Field(
        None,
        description="The person's track id (stable across frames); absent before the track is confirmed.",
    )


class DetectionsDoc(Model):
    """The latest boxes and scores of one camera (empty before the first pass)."""

    model_config = example(
        {
            "v": 1,
            "camera": "cam0",
            "timestamp": _LATEST["timestamp"],
            "frame": _LATEST["frame"],
            "count": 1,
            "detections": [{"bbox": [512.0, 400.5, 60.0, 140.0, 35.0], "score": 0.91}],
        }
    )
    v: SchemaVersion = 1
    camera: CameraId
    timestamp: ResultTime
    frame: ResultFrame
    count: LatestCount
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

    model_config = example(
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
    )
    camera: CameraId
    since: str = Field(description="Start of the window (ISO 8601 UTC, inclusive).")
    until: str = Field(description="End of the window (ISO 8601 UTC, exclusive).")
    step: float | None = Field(description="Seconds per bucket; null for raw rows.")
    points: list[HistoryPointDoc] = Field(description="Buckets in time order.")


def media_responses(media_type: str, description: str, *statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` of a route whose 200 is ``media_type`` (not JSON), with the errors."""
    return {**error_responses(*statuses), 200: {"content": {media_type: {}}, "description": description}}


def error_responses(*statuses: int, **described: str) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries with :class:`ErrorBody` for each status; ``described`` overrides
    a status's description (``s404="Unknown camera or zone."``)."""
    text = {
        400: "A combination of parameters the route refuses.",
        401: "Missing or wrong token.",
        404: "Unknown camera.",
        413: "Request body too large.",
        422: "Invalid parameters.",
        503: "Not available yet.",
    }
    text.update({int(k.removeprefix("s")): v for k, v in described.items()})
    return {s: {"model": ErrorBody, "description": text.get(s, "Error.")} for s in statuses}
