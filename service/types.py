"""Plain data passed between the daemon's parts. Imports nothing else from ``service``.

Boxes are ``[cx, cy, w, h, degrees clockwise]`` in pixels of the camera's original frame; times are
seconds since the Unix epoch (float, UTC) unless a name says otherwise.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Protocol

CameraId = str
"""A camera's id: letters, digits, ``-`` and ``_`` (it is part of URLs and Zenoh keys)."""

SCHEMA_VERSION = 1
"""Version of the JSON documents published over Zenoh and WebSocket (field ``"v"``)."""


def iso_utc(timestamp: float) -> str:
    """``1700000000.25`` -> ``"2023-11-14T22:13:20.250Z"`` (ISO 8601, UTC, milliseconds)."""
    return datetime.fromtimestamp(timestamp, tz=UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def parse_time(name: str, text: str) -> float:
    """``"1767268800"`` or ISO 8601 ``"2026-01-01T12:00:00Z"`` (no offset: UTC) -> epoch seconds.

    ``ValueError`` naming ``name`` when ``text`` is neither, or is outside 1970..5138.
    """
    value = text.strip()
    try:
        seconds = float(value)
    except ValueError:
        try:
            parsed = datetime.fromisoformat(value)
        except ValueError:
            raise ValueError(f"{name}: {text!r} is neither an ISO 8601 time nor epoch seconds") from None
        if parsed.tzinfo is None:
            parsed = parsed.replace(tzinfo=UTC)
        seconds = parsed.timestamp()
    if not math.isfinite(seconds) or not 0 <= seconds < 1e11:
        raise ValueError(f"{name}: {text!r} is out of range")
    return seconds


def people_count(smoothed: float) -> int:
    """The headline number shown for a camera: the smoothed count rounded half up (``9.5`` -> 10).

    The same number is burned into the video and shown big on the web pages (JavaScript's
    ``Math.round`` of ``smoothed``); the raw count of the latest pass is shown beside it.
    """
    return math.floor(smoothed + 0.5) if math.isfinite(smoothed) else 0


class CameraState(enum.StrEnum):
    """Life cycle of one camera source."""

    STARTING = "starting"
    STREAMING = "streaming"
    STALLED = "stalled"
    RECONNECTING = "reconnecting"
    FAILED = "failed"
    STOPPED = "stopped"


@dataclass(frozen=True, slots=True)
class Detection:
    """One person: ``box`` is ``(cx, cy, w, h, degrees clockwise)`` in original pixels; ``track_id``
    the person's confirmed track (None when tracking is off or the track is not confirmed yet)."""

    box: tuple[float, float, float, float, float]
    score: float
    track_id: int | None = None

    def to_json(self) -> dict[str, object]:
        doc: dict[str, object] = {"bbox": [round(v, 2) for v in self.box], "score": round(self.score, 4)}
        if self.track_id is not None:
            doc["track_id"] = self.track_id
        return doc


@dataclass(frozen=True, slots=True)
class ZoneFigure:
    """One zone at one pass: ``count`` tracked people inside, their dwell times in seconds."""

    zone: str
    count: int
    mean_dwell_s: float
    max_dwell_s: float
    track_ids: tuple[int, ...] = ()
    visits: tuple[tuple[int, float, float], ...] = ()
    """``(track id, entered at, left at)`` (epoch seconds) of the visits that ended in this pass: the
    person was seen outside, or not seen for ``tracking.zone_exit_after_s`` (the history stores
    them; not part of the JSON document)."""

    def to_json(self) -> dict[str, object]:
        return {"zone": self.zone, "count": self.count, "mean_dwell_s": round(self.mean_dwell_s, 2),
                "max_dwell_s": round(self.max_dwell_s, 2), "track_ids": list(self.track_ids)}  # fmt: skip


@dataclass(frozen=True, slots=True)
class LineFigure:
    """One counting line at one pass: in/out totals and the crossings of this pass (``"in"``/``"out"``)."""

    line: str
    total_in: int
    total_out: int
    crossings: tuple[tuple[int, str], ...] = ()
    """``(track id, direction)`` of the crossings completed in this pass."""
    crossed_at: tuple[float, ...] = ()
    """When each of ``crossings`` happened (epoch seconds; a crossing may be reported a few passes
    later). Empty: at the pass's own timestamp. Not part of the JSON document."""

    def to_json(self) -> dict[str, object]:
        return {"line": self.line, "in": self.total_in, "out": self.total_out,
                "crossings": [{"track_id": t, "direction": d} for t, d in self.crossings]}  # fmt: skip


@dataclass(frozen=True, slots=True)
class CountSnapshot:
    """The result of one detection pass on one camera frame.

    ``count`` is the number of boxes after ONMS inside the region of interest; ``smoothed`` is the
    median of the last few counts; ``frame`` is the source frame's index; ``latency_s`` is the time
    from the frame's arrival to this result.
    """

    camera: CameraId
    count: int
    smoothed: float
    timestamp: float
    frame: int
    detections: tuple[Detection, ...] = ()
    latency_s: float = 0.0
    zones: tuple[ZoneFigure, ...] = ()
    """The camera's zones at this pass (empty without tracking or zones)."""
    lines: tuple[LineFigure, ...] = ()
    """The camera's counting lines at this pass (empty without tracking or lines)."""
    carried_s: float | None = None
    """None: ``frame`` was detected. Else the frame had not changed since the last detected one
    (``model.max_carry_s``), so that pass's count, boxes, zones and lines stand (without its
    crossings and visits, already reported): seconds since that pass."""

    @property
    def carried(self) -> bool:
        """Whether this count was carried from an earlier pass (the frame had not changed)."""
        return self.carried_s is not None

    def count_json(self) -> dict[str, object]:
        """The contract's count document: ``{"v", "camera", "count", "smoothed", "timestamp", "frame",
        "carried", "carried_s"}`` (``carried_s`` 0.0 for a detected frame)."""
        return {
            "v": SCHEMA_VERSION,
            "camera": self.camera,
            "count": self.count,
            "smoothed": self.smoothed,
            "timestamp": iso_utc(self.timestamp),
            "frame": self.frame,
            "carried": self.carried,
            "carried_s": round(self.carried_s or 0.0, 3),
        }

    def detections_json(self) -> dict[str, object]:
        """The contract's detections document (boxes and scores)."""
        return {
            "v": SCHEMA_VERSION,
            "camera": self.camera,
            "timestamp": iso_utc(self.timestamp),
            "frame": self.frame,
            "detections": [d.to_json() for d in self.detections],
        }


@dataclass(frozen=True, slots=True)
class CameraStatus:
    """A camera's state, published when it changes. ``detail`` never holds credentials."""

    camera: CameraId
    state: CameraState
    timestamp: float
    detail: str = ""
    reconnects: int = 0

    def to_json(self) -> dict[str, object]:
        return {
            "v": SCHEMA_VERSION,
            "camera": self.camera,
            "state": self.state.value,
            "timestamp": iso_utc(self.timestamp),
            "detail": self.detail,
            "reconnects": self.reconnects,
        }


@dataclass(frozen=True, slots=True)
class VideoFormat:
    """What a consumer needs to start decoding a camera's H.264 stream.

    ``sps``/``pps`` are raw NAL units (no start code); ``codec`` is the RFC 6381 string for MSE,
    for example ``"avc1.64001f"``; ``time_base`` is the pts unit in seconds (``1/90000``).
    """

    width: int
    height: int
    fps: float
    sps: bytes
    pps: bytes
    codec: str
    time_base: float = 1 / 90000


@dataclass(frozen=True, slots=True)
class VideoSample:
    """One H.264 access unit in Annex-B form; a keyframe carries SPS and PPS before its slices.

    ``pts`` counts ``VideoFormat.time_base`` units; ``timestamp`` is wall-clock encode time.
    """

    camera: CameraId
    data: bytes
    pts: int
    keyframe: bool
    timestamp: float
    sequence: int = 0


@dataclass(frozen=True, slots=True)
class CameraInfo:
    """A configured camera as the API shows it. ``source`` is the URL with credentials removed."""

    id: CameraId
    name: str
    source: str
    roi: dict[str, object] | None = None
    tags: tuple[str, ...] = field(default_factory=tuple)
    zones: tuple[str, ...] = ()
    """The ids of the camera's configured zones (``cameras[].zones``)."""
    lines: tuple[str, ...] = ()
    """The ids of the camera's configured counting lines (``cameras[].lines``)."""


@dataclass(frozen=True, slots=True)
class HistoryPoint:
    """One bucket of a camera's count history: ``start`` is the bucket's first second (epoch)."""

    start: float
    count: float
    """Mean raw count in the bucket (the raw count itself when the bucket is one row)."""
    smoothed: float
    minimum: int
    maximum: int
    samples: int


@dataclass(frozen=True, slots=True)
class ZoneVisit:
    """A completed stay of one tracked person in a zone: epoch seconds in, last seen inside."""

    track_id: int
    entered_at: float
    left_at: float

    @property
    def dwell_s(self) -> float:
        """Seconds inside (``left_at - entered_at``)."""
        return self.left_at - self.entered_at


@dataclass(frozen=True, slots=True)
class VisitHistory:
    """A zone's completed visits in a time range: the first ``limit`` rows, oldest first, and the
    summary over every visit in the range (``visits`` may exceed ``len(rows)``)."""

    rows: tuple[ZoneVisit, ...]
    visits: int
    mean_dwell_s: float
    """Mean dwell in seconds over the range's visits (0 when there are none)."""
    max_dwell_s: float


@dataclass(frozen=True, slots=True)
class LineCrossing:
    """One counted crossing of a line: the track, ``"in"`` or ``"out"``, the pass's epoch seconds."""

    track_id: int
    direction: str
    timestamp: float


@dataclass(frozen=True, slots=True)
class CrossingHistory:
    """A line's crossings in a time range: the first ``limit`` rows, oldest first, and the in/out
    totals over every crossing in the range."""

    rows: tuple[LineCrossing, ...]
    total_in: int
    total_out: int


class HistoryReader(Protocol):
    """Read side of the history store, as the API and the Zenoh queryable use it."""

    def query(
        self, camera: CameraId, since: float, until: float, step: float | None = None, limit: int = 10_000
    ) -> list[HistoryPoint]:
        """Points with ``since <= start < until``; ``step`` seconds per bucket (None: raw rows)."""
        ...

    def zone_visits(
        self, camera: CameraId, zone: str, since: float, until: float, limit: int = 10_000
    ) -> VisitHistory:
        """The zone's visits that ended in ``[since, until)`` (epoch seconds)."""
        ...

    def line_crossings(
        self, camera: CameraId, line: str, since: float, until: float, limit: int = 10_000
    ) -> CrossingHistory:
        """The line's crossings in ``[since, until)`` (epoch seconds)."""
        ...


@dataclass(frozen=True, slots=True)
class ZenohLink:
    """The Zenoh session's link to the network, as health, ``/metrics`` and ``sd_notify`` show it.

    ``endpoints`` are the configured connect endpoints: with some, the link is *up* only while at
    least one router or peer is connected; without, an open session is enough (nobody is expected).
    """

    open: bool = False
    """The session is open (a client-mode session cannot open while no router answers)."""
    routers: int = 0
    peers: int = 0
    endpoints: tuple[str, ...] = ()
    error: str = ""
    """Why the session is not open (empty once it is)."""

    @property
    def up(self) -> bool:
        return self.open and (not self.endpoints or self.routers + self.peers > 0)

    @property
    def problem(self) -> str | None:
        """One line saying why the link is not up (None while it is)."""
        if self.up:
            return None
        where = ", ".join(self.endpoints) or "the network"
        if not self.open:
            return f"session not open, retrying {where}" + (f": {self.error}" if self.error else "")
        return f"no router or peer connected on {where} (redialling)"


@dataclass(frozen=True, slots=True)
class MqttStats:
    """The MQTT publisher's link to its broker and its counters, as ``/metrics`` reads them."""

    broker: str
    """``mqtt://host:port`` or ``mqtts://host:port`` (never credentials)."""
    connected: bool = False
    connects: int = 0
    """Sessions the broker accepted since the start."""
    published: int = 0
    """Messages the broker acknowledged (QoS 1)."""
    dropped: int = 0
    """Events (crossings, visits) dropped: the outbox was full while the broker was slow or away."""
    coalesced: int = 0
    """Retained states replaced by a newer value before they were sent (not lost: superseded)."""
    waiting: int = 0
    """Messages not acknowledged yet: in the outbox, or sent and waiting for the broker."""


class AdaptationState(enum.StrEnum):
    """Where a camera's background site adaptation stands (``service.adaptation``)."""

    COLLECTING = "collecting"
    """Taking distinct frames from the camera, ``interval_s`` apart."""
    ADAPTING = "adapting"
    """The adaptation process runs (teacher labels, then fine-tuning within ``minutes``)."""
    ADAPTED = "adapted"
    """The camera runs the adapted weights."""
    REJECTED = "rejected"
    """The adapted weights did not beat the starting ones by ``min_gain``: the camera keeps its weights."""
    FAILED = "failed"
    """The adaptation process failed (``error`` says why); the camera keeps its weights and it is tried
    again at ``next_try_at``."""


@dataclass(frozen=True, slots=True)
class AdaptationStatus:
    """A camera's background adaptation, as ``GET /api/v1/cameras/{id}/adaptation`` shows it.

    ``before``/``after``: the starting and the adapted weights' agreement with the teacher on the
    held-back frames (``ap50``, ``ap``, ``count_mae``, ``count_bias``, ``conf``); ``weights``: the
    adapted file (set once one was written); times are epoch seconds.
    """

    state: AdaptationState
    frames: int
    frames_needed: int
    updated_at: float
    started_at: float | None = None
    finished_at: float | None = None
    before: dict[str, float] | None = None
    after: dict[str, float] | None = None
    weights: str | None = None
    error: str | None = None
    runs: int = 0
    """Adaptation processes finished (accepted or not) since this camera's frames were first collected."""
    retries: int = 0
    """Failed tries in a row (0 after one that did not fail)."""
    next_try_at: float | None = None
    """When a failed adaptation is tried again (None: not failed, or no more tries until a restart)."""

    def to_json(self) -> dict[str, object]:
        return {
            "v": SCHEMA_VERSION,
            "state": str(self.state),
            "frames": self.frames,
            "frames_needed": self.frames_needed,
            "updated_at": iso_utc(self.updated_at),
            "started_at": iso_utc(self.started_at) if self.started_at is not None else None,
            "finished_at": iso_utc(self.finished_at) if self.finished_at is not None else None,
            "before": self.before,
            "after": self.after,
            "weights": self.weights,
            "error": self.error,
            "runs": self.runs,
            "retries": self.retries,
            "next_try_at": iso_utc(self.next_try_at) if self.next_try_at is not None else None,
        }


class CountingPhase(enum.StrEnum):
    """Where a camera stands in the ``model.detector: auto`` lifecycle (``service.counting``)."""

    LEARNING = "learning"
    """The teacher counts; SARM is being adapted to the camera in the background."""
    PROVEN = "proven"
    """SARM counts: its adapted weights agreed with the teacher; the teacher audits one frame now and then."""
    DRIFTED = "drifted"
    """The audits fell below the agreement bar: the teacher counts again and SARM learns the camera again."""


@dataclass(frozen=True, slots=True)
class Agreement:
    """SARM against the teacher on one camera: ``ap50`` (AP at IoU 0.5, the teacher's confident boxes
    as truth), ``count_error`` (mean absolute count difference per frame) and ``count_bias`` (mean
    signed difference, SARM minus teacher: how many people a frame SARM counts too many) over
    ``frames`` frames; None before any frame was compared."""

    ap50: float | None = None
    count_error: float | None = None
    frames: int = 0
    count_bias: float | None = None

    def to_json(self) -> dict[str, object]:
        return {
            "ap50": None if self.ap50 is None else round(self.ap50, 4),
            "count_error": None if self.count_error is None else round(self.count_error, 4),
            "count_bias": None if self.count_bias is None else round(self.count_bias, 4),
            "frames": self.frames,
        }


@dataclass(frozen=True, slots=True)
class CountingStatus:
    """Which detector counts a camera and why: the ``counting`` object of the camera and count
    documents (HTTP, Zenoh status). ``detector`` is ``"teacher"`` or ``"sarm"``; ``agreement`` is the
    held-back frames' agreement while learning, then the audits' rolling one; ``since`` (epoch
    seconds) when the phase began; ``reason`` one line (why it counts with this detector)."""

    detector: str
    phase: CountingPhase
    agreement: Agreement = Agreement()
    since: float = 0.0
    reason: str = ""
    audits_skipped: int = 0
    """Audits that abstained (the teacher is unreliable on the frame: too dark or noisy)."""

    def to_json(self) -> dict[str, object]:
        return {
            "detector": self.detector,
            "phase": str(self.phase),
            "agreement": self.agreement.to_json(),
            "since": iso_utc(self.since) if self.since else None,
            "reason": self.reason,
        }
