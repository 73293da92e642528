"""Pydantic models of the configuration file. Unknown keys are refused; every field is documented.

Sections: ``cameras``, ``model``, ``video``, ``zenoh``, ``http``, ``store``, ``hls``, ``rtsp``, ``mqtt``. Defaults work: a file with
only one camera's ``source`` runs.
"""

from __future__ import annotations

import ipaddress
import re
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import urlsplit

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, SecretStr, field_validator, model_validator
from pydantic_core import PydanticCustomError


def located_error(loc: tuple[str | int, ...], message: str) -> PydanticCustomError:
    """An error of a whole-file check that belongs to one key: ``service.config.load`` reports it at
    ``loc`` (``("cameras", 0, "weights")``) instead of the top level."""
    return PydanticCustomError("located", message, {"loc": loc})


class Section(BaseModel):
    """Base of every section: unknown keys are errors, values are checked on assignment too."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


class CircleRoi(Section):
    """A circular region of interest in the camera's original pixels."""

    type: Literal["circle"] = Field("circle", description="Region kind.")
    cx: float = Field(title="Centre x", description="Centre x in original image pixels.")
    cy: float = Field(title="Centre y", description="Centre y in original image pixels.")
    r: float = Field(gt=0, title="Radius", description="Radius in original image pixels.")


class PolygonRoi(Section):
    """A polygonal region of interest; a person counts when the box centre lies inside."""

    type: Literal["polygon"] = Field("polygon", description="Region kind.")
    points: list[tuple[float, float]] = Field(
        min_length=3, title="Vertices", description="Polygon vertices [[x, y], ...] in original image pixels."
    )


Roi = Annotated[CircleRoi | PolygonRoi, Field(discriminator="type")]

ZONE_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _zone_id(value: str) -> str:
    if not ZONE_ID.match(value):
        raise ValueError("must be 1-64 letters, digits, '-' or '_' (it is part of URLs and Zenoh keys)")
    return value


def _inside_image(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    for x, y in points:
        if x < 0 or y < 0:
            raise ValueError(
                f"point [{x:g}, {y:g}] is outside the image (pixels count from 0 at the top left)"
            )
    return points


class CircleZone(CircleRoi):
    """A named circular zone: its people are counted and their dwell times kept."""

    id: Annotated[str, AfterValidator(_zone_id)] = Field(
        title="Zone id",
        description="Letters, digits, '-' and '_'; unique per camera; used in URLs and Zenoh keys.",
    )

    @model_validator(mode="after")
    def _centre_inside(self) -> CircleZone:
        _inside_image([(self.cx, self.cy)])
        return self


class PolygonZone(PolygonRoi):
    """A named polygonal zone: its people (box centres inside) are counted and their dwell times kept."""

    id: Annotated[str, AfterValidator(_zone_id)] = Field(
        title="Zone id",
        description="Letters, digits, '-' and '_'; unique per camera; used in URLs and Zenoh keys.",
    )

    @field_validator("points")
    @classmethod
    def _points_inside(cls, points: list[tuple[float, float]]) -> list[tuple[float, float]]:
        return _inside_image(points)


Zone = Annotated[CircleZone | PolygonZone, Field(discriminator="type")]


class LineConfig(Section):
    """A named counting line (a doorway): people crossing it are counted in and out."""

    id: Annotated[str, AfterValidator(_zone_id)] = Field(
        title="Line id",
        description="Letters, digits, '-' and '_'; unique per camera; used in URLs and Zenoh keys.",
    )
    points: tuple[tuple[float, float], tuple[float, float]] = Field(
        title="End points", description="The two ends [[x1, y1], [x2, y2]] in original image pixels."
    )
    in_side: Literal["left", "right"] = Field(
        "right",
        title="Inside",
        description="Which side counts as in, looking from the first point to the second on the image "
        "(x right, y down).",
    )

    @field_validator("points")
    @classmethod
    def _nonzero(
        cls, points: tuple[tuple[float, float], tuple[float, float]]
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        (x1, y1), (x2, y2) = points
        if x1 == x2 and y1 == y2:
            raise ValueError("the line has zero length (both points are the same)")
        _inside_image(list(points))
        return points


class TrackingConfig(Section):
    """The people tracker (``models.track``): ids across frames, door lines and zones."""

    enabled: bool = Field(True, description="Track people across frames (track ids on boxes, zones, lines).")
    count: Literal["detections", "tracks"] = Field(
        "detections",
        description="The camera's count: 'detections' (default) the boxes of each pass inside the ROI, "
        "as without tracking; 'tracks' the confirmed tracks seen in the pass inside the ROI (a "
        "one-frame false box never counts; a new person counts from their second pass).",
    )
    hold_passes: int = Field(
        5,
        ge=0,
        le=100,
        description="With count 'tracks': a confirmed track missed for up to this many "
        "passes still counts (a missed detection does not drop the count).",
    )
    confirm_hits: int = Field(2, ge=1, le=30, description="Matched frames before a new track is confirmed.")
    appearance: bool = Field(
        True,
        description="Give the tracker each box's colours (a few mean colours from the frame): a track "
        "missed for a frame is not taken up again by a box of other colours.",
    )
    max_lost: int = Field(
        15, ge=0, le=600, description="Frames a track survives unseen before it is dropped."
    )
    line_hysteresis_px: float = Field(
        6.0,
        ge=0,
        le=200,
        description="Dead band either side of a line, pixels: jitter inside it never counts.",
    )
    zone_exit_after_s: float = Field(
        2.0,
        ge=0,
        le=600,
        description="A person unseen this long has left a zone (the visit ends when last seen).",
    )


class AdaptationConfig(Section):
    """Site adaptation in the background: the daemon collects this camera's frames, runs
    ``occupancy adapt`` on them in a low-priority process and keeps the adapted weights when they
    agree better with the teacher (``service.adaptation``). With ``model.detector: auto`` it is how a
    camera learns: SARM counts there once the adapted weights pass ``model.auto``'s agreement bar."""

    enabled: bool | None = Field(
        None,
        description="Adapt the SARM weights to this camera on its own frames; empty: on with "
        "model.detector auto (the default), off with sarm and teacher. false turns learning off: an auto "
        "camera then counts with the teacher.",
    )
    frames: int = Field(
        48, ge=4, le=2000, description="Distinct frames to collect before adapting (a fifth are held back)."
    )
    interval_s: float = Field(
        3.0,
        ge=0,
        le=3600,
        description="Seconds between collected frames, so they spread over people and movement.",
    )
    min_change: float = Field(
        2.0,
        ge=0,
        le=255,
        description="A frame this close to the last one kept (mean grey levels at a lit room's contrast) is skipped.",
    )
    burst: int = Field(
        5,
        ge=1,
        le=15,
        description="Each held-back frame is followed by this many frames in all (itself included), taken "
        "burst_gap_s apart; the teacher's labels of it are refined across them, so the check that proves "
        "the camera is less noisy (docs/LIFECYCLE.md). 1: no bursts.",
    )
    burst_gap_s: float = Field(
        0.2, ge=0, le=10, description="Seconds between the frames of a burst (at least one new frame)."
    )
    burst_all: bool = Field(
        False,
        description="Take every collected frame as a burst, not only the held-back ones: the training labels "
        "are refined too (in the study the darkened AP50 rose 0.696 -> 0.791), for five times the "
        "labelling (about 4 minutes more a round on 2 cores; docs/LIFECYCLE.md).",
    )
    minutes: float = Field(8.0, gt=0, le=1440, description="Fine-tuning budget in minutes of one round.")
    threads: int = Field(1, ge=1, le=256, description="Threads of the adaptation process.")
    nice: int = Field(19, ge=0, le=19, description="Niceness of the adaptation process (19: only idle CPU).")
    min_gain: float = Field(
        0.02,
        ge=-1,
        le=1,
        description="The adapted weights replace the camera's when their AP50 agreement with the teacher on the "
        "held-back frames beats the starting weights' by at least this much (under model.detector auto also "
        "when their AP50 is within this of the starting weights' and their counts nearer the teacher's).",
    )
    repeat_h: float = Field(
        0.0, ge=0, le=8760, description="Collect fresh frames and adapt again after this many hours; 0: once."
    )
    retry_min_s: float = Field(
        30.0,
        gt=0,
        le=86400,
        description="First wait before a failed adaptation is tried again (doubles each time).",
    )
    retry_max_s: float = Field(
        3600.0, gt=0, le=86400, description="Longest wait between tries of a failing adaptation."
    )
    max_retries: int | None = Field(
        8,
        ge=0,
        description="Failed tries in a row after which the camera stops trying until a restart; empty: never.",
    )
    max_bytes: int = Field(
        200_000_000,
        ge=1_000_000,
        description="Most bytes a set of collected frames may take on disk; collecting stops there "
        "(under auto the next round's set is kept while a round runs: up to twice this in all).",
    )
    keep_frames: bool = Field(
        False, description="Keep the collected frames after a successful adaptation (else they are deleted)."
    )

    @model_validator(mode="after")
    def _retry_order(self) -> AdaptationConfig:
        if self.retry_max_s < self.retry_min_s:
            raise ValueError("retry_max_s must be at least retry_min_s")
        return self


CAMERA_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class CameraConfig(Section):
    """One camera (or file, or image sequence)."""

    id: str = Field(
        title="Camera id", description="Letters, digits, '-' and '_'; used in URLs and Zenoh keys."
    )
    name: str = Field(
        "", title="Display name", description="Name shown on the dashboard; defaults to the id."
    )
    source: str = Field(
        title="Source",
        description="rtsp://, rtsps://, http(s):// (MJPEG, HLS), a video file, an image folder or glob, "
        "or a V4L2 device such as /dev/video0.",
    )
    rtsp_transport: Literal["tcp", "udp"] = Field(
        "tcp", description="RTSP transport (TCP survives NAT and loss)."
    )
    loop: bool = Field(False, description="Play a file or image sequence again from the start when it ends.")
    weights: Path | None = Field(
        None,
        description="This camera's own SARM weights (for example from `occupancy adapt` on its frames); "
        "model.weights when empty. Reloaded, like model.weights, when the file changes or on SIGHUP.",
    )
    fps: float | None = Field(
        None, gt=0, le=120, description="Cap on frames taken from the source per second."
    )
    roi: Roi | None = Field(None, title="Region of interest", description="Only people inside are counted.")
    zones: list[Zone] = Field(
        default_factory=list,
        description="Named polygons or circles: each one's count and the dwell times of the people in it.",
    )
    lines: list[LineConfig] = Field(
        default_factory=list, description="Named two-point counting lines (doorways) with in/out totals."
    )
    tracking: TrackingConfig = Field(
        default_factory=lambda: TrackingConfig(), description="Tracking, the kind of count, lines and zones."
    )
    adaptation: AdaptationConfig = Field(
        default_factory=lambda: AdaptationConfig(),
        description="Site adaptation in the background on this camera's frames (on by default with "
        "model.detector auto).",
    )
    enabled: bool = Field(True, description="Set false to keep a camera in the file without running it.")
    open_timeout_s: float = Field(
        10.0, gt=0, le=120, description="Give up opening the source after this many seconds."
    )
    stall_timeout_s: float = Field(
        5.0, gt=0, le=60, description="No frame for this many seconds: the camera is stalled and reopened."
    )
    reconnect_min_s: float = Field(
        1.0, gt=0, le=60, description="First delay before reopening a failed source (doubles each try)."
    )
    reconnect_max_s: float = Field(
        5.0,
        gt=0,
        le=300,
        description="Longest delay between reopening tries (jitter stays inside [min, max]): a camera back "
        "after an outage is reopened within about this long. Raise it for many cameras behind one slow link.",
    )
    max_failures: int | None = Field(
        None,
        ge=1,
        description="Give up (state 'failed') after this many failed opens in a row; never when empty.",
    )

    @field_validator("id")
    @classmethod
    def _check_id(cls, value: str) -> str:
        if not CAMERA_ID.match(value):
            raise ValueError("must be 1-64 letters, digits, '-' or '_'")
        return value

    @model_validator(mode="after")
    def _default_name(self) -> CameraConfig:
        if not self.name:
            self.name = self.id
        return self

    @field_validator("zones", "lines")
    @classmethod
    def _unique_zone_ids(cls, items: list[Any]) -> list[Any]:
        seen: set[str] = set()
        for item in items:
            if item.id in seen:
                raise ValueError(f"id {item.id!r} appears twice")
            seen.add(item.id)
        return items


class AutoConfig(Section):
    """How ``model.detector: auto`` decides, per camera, whether SARM has learnt it (``service.counting``)."""

    min_agreement: float = Field(
        0.8,
        gt=0,
        le=1,
        description="AP50 agreement with the teacher (held-back frames, then the audits) a camera's SARM "
        "weights need to count there. The teacher is not the truth: on the office camera adapted SARMs "
        "with AP50 0.84-0.86 on the hand labels (the teacher 0.88) agreed with it at 0.76-0.83.",
    )
    max_count_error: float = Field(
        0.5,
        ge=0,
        le=1000,
        description="Largest mean signed count difference to the teacher per frame (SARM counting too "
        "many or too few on average; a frame's own noise averages out) for the same, against its "
        "counts refined across the held-back frames' bursts.",
    )
    max_count_mae: float = Field(
        1.5,
        ge=0,
        le=1000,
        description="Largest mean absolute count difference per frame for the same. The counts are checked "
        "against the teacher's refined across each held-back frame's burst (adaptation.burst): on the "
        "office camera the one weights that counted the hand labels as well as the teacher (error 0.67) "
        "differed from those by 1.27, four that counted worse by 1.7-1.9 (docs/LIFECYCLE.md).",
    )
    audit_interval_s: float = Field(
        60.0,
        gt=0,
        le=86400,
        description="Seconds between audits of a proven camera (the teacher checks one frame).",
    )
    audit_window: int = Field(
        30, ge=2, le=10000, description="Audited frames the rolling agreement is measured over."
    )
    teacher_hz: float = Field(
        0.5,
        gt=0,
        le=30,
        description="Teacher passes per second per learning camera (the rest of the CPU goes to the "
        "adaptation process; the tracker carries the boxes in between).",
    )
    min_brightness: float = Field(
        80.0,
        ge=0,
        le=255,
        description="An audit abstains on frames whose 90th-percentile grey level is under this (the teacher "
        "is unreliable in the dark; SARM keeps counting).",
    )
    max_noise: float = Field(
        4.0,
        ge=0,
        le=255,
        description="An audit abstains on frames noisier than this (median absolute Laplacian, grey levels).",
    )


class ModelConfig(Section):
    """The detector."""

    detector: Literal["auto", "sarm", "teacher"] = Field(
        "auto",
        description="auto (the default): each camera counts with the teacher while SARM learns it in the "
        "background, then with SARM once its adapted weights agree with the teacher (audited from then on); "
        "sarm: the SARM rotated-YOLO weights only (fast); teacher: the COCO-trained rotate-and-detect teacher "
        "only (about 1 pass per second on 2 cores; the video stays at the camera's rate). weights, variant, "
        "input_size and backend are SARM's.",
    )
    auto: AutoConfig = Field(
        default_factory=lambda: AutoConfig(), description="The auto detector's settings."
    )
    weights: Path | None = Field(None, description="Weights file; the bundled default when empty.")
    variant: str | None = Field(None, description="Network variant; taken from the weights file when empty.")
    input_size: int | None = Field(
        None,
        ge=64,
        le=2048,
        description="Square network input in pixels (multiple of 32); weights' own when empty.",
    )
    backend: Literal["torch", "onnxruntime"] = Field("torch", description="Inference backend.")
    device: str = Field("cpu", description="torch device: cpu, cuda, cuda:1 ...")
    conf_threshold: float | None = Field(
        None, gt=0, lt=1, description="Counting confidence threshold; the weights' own when empty."
    )
    nms_threshold: float | None = Field(
        None, gt=0, lt=1, description="ONMS IoU threshold; the weights' own when empty."
    )
    box_merge: bool = Field(
        True,
        description="Refit each kept box to the candidates ONMS suppressed for it (tighter boxes, same count).",
    )
    radial_angles: bool = Field(
        True,
        description="Boxes away from the fisheye centre take the radial angle, as people stand in an "
        "overhead fisheye image (tighter boxes); turn off for an overhead camera that is not fisheye.",
    )
    detect_hz: float | None = Field(
        None,
        gt=0,
        le=120,
        description="Detection passes per second per camera; as fast as possible when empty.",
    )
    max_carry_s: float = Field(
        2.0,
        ge=0,
        le=60,
        description="A camera whose picture has not changed since its last detection pass (min_change) is "
        "not detected again: its count and boxes stand, marked carried, and the pass goes to a camera that "
        "changed; but every camera is detected at least this often, so a person who sits still is not "
        "lost. 0: every new frame is detected (no gating).",
    )
    min_change: float = Field(
        0.2,
        ge=0,
        le=255,
        description="A frame closer than this to the camera's last detected one (mean grey levels of 64x64 "
        "thumbnails at a lit room's contrast, the measure of adaptation.min_change) has not changed "
        "(max_carry_s). Far under adaptation's: one person is a small part of a fisheye frame (rendered "
        "rooms: sensor noise 0.10-0.13, a person walking in 0.2 and more).",
    )
    threads: int | None = Field(
        None,
        ge=1,
        le=256,
        description="torch intra-op threads; when empty, the cores minus one (decoding and encoding need the rest).",
    )
    smoothing_window: int = Field(
        5, ge=1, le=301, description="Counts in the median that gives the smoothed count."
    )

    @field_validator("input_size")
    @classmethod
    def _multiple_of_32(cls, value: int | None) -> int | None:
        if value is not None and value % 32:
            raise ValueError("must be a multiple of 32")
        return value

    @model_validator(mode="after")
    def _sarm_options_only_for_sarm(self) -> ModelConfig:
        if self.detector == "teacher":
            given = [n for n in ("weights", "variant", "input_size") if getattr(self, n) is not None]
            if given:
                raise ValueError(
                    f"{', '.join(given)}: options of the SARM detector, not of detector: teacher"
                )
        return self


class VideoConfig(Section):
    """The annotated H.264 output, one encoder per camera."""

    max_side: int = Field(
        1024, ge=160, le=4096, description="Longest side of the output in pixels (scaled down only)."
    )
    fps: float | None = Field(
        None, gt=0, le=60, description="Cap on the output frame rate; the source's when empty."
    )
    bitrate_kbps: int = Field(2000, ge=100, le=50_000, description="Target bit rate in kbit/s.")
    gop: int = Field(30, ge=1, le=600, description="Frames from one keyframe to the next (fixed GOP).")
    preset: Literal["ultrafast", "superfast", "veryfast", "faster", "fast", "medium"] = Field(
        "ultrafast", description="x264 preset; faster presets cost less CPU."
    )
    jpeg_quality: int = Field(80, ge=10, le=100, description="Quality of snapshots and the MJPEG stream.")


class ZenohTls(Section):
    """Certificates for ``tls/`` endpoints (zenoh's ``transport/link/tls``); PEM files."""

    root_ca_certificate: Path | None = Field(
        None,
        description="CA certificate that the other side's certificate must be signed by (needed to "
        "connect to a tls/ endpoint, and to check clients' certificates with enable_mtls).",
    )
    listen_certificate: Path | None = Field(
        None, description="This box's certificate, presented on tls/ listen endpoints."
    )
    listen_private_key: Path | None = Field(None, description="The private key of listen_certificate.")
    connect_certificate: Path | None = Field(
        None, description="This box's client certificate, presented when connecting (mutual TLS)."
    )
    connect_private_key: Path | None = Field(None, description="The private key of connect_certificate.")
    enable_mtls: bool = Field(
        False, description="Mutual TLS: listeners accept only peers with a certificate signed by the CA."
    )
    verify_name_on_connect: bool = Field(
        True, description="Check that the certificate of an endpoint connected to names its host."
    )

    @model_validator(mode="after")
    def _pairs(self) -> ZenohTls:
        for cert, key in (
            ("listen_certificate", "listen_private_key"),
            ("connect_certificate", "connect_private_key"),
        ):
            if (getattr(self, cert) is None) != (getattr(self, key) is None):
                raise ValueError(f"{cert} and {key} go together")
        if self.enable_mtls and self.root_ca_certificate is None:
            raise ValueError("enable_mtls needs root_ca_certificate (the CA of the clients' certificates)")
        return self

    def link_config(self) -> dict[str, str | bool]:
        """The ``transport/link/tls`` object for ``zenoh.Config`` (only the keys that are set)."""
        out: dict[str, str | bool] = {
            "enable_mtls": self.enable_mtls,
            "verify_name_on_connect": self.verify_name_on_connect,
        }
        for name in (
            "root_ca_certificate",
            "listen_certificate",
            "listen_private_key",
            "connect_certificate",
            "connect_private_key",
        ):
            value = getattr(self, name)
            if value is not None:
                out[name] = str(value)
        return out


ZENOH_LOOPBACK_LISTEN: dict[str, list[str]] = {
    "peer": ["tcp/127.0.0.1:0"],
    "router": ["tcp/127.0.0.1:7447"],
    "client": [],
}
"""Listen endpoints when ``zenoh.listen`` is empty: loopback only (zenoh's own default is every interface)."""


class ZenohConfig(Section):
    """Eclipse Zenoh publishing."""

    enabled: bool = Field(True, description="Publish over Zenoh.")
    mode: Literal["peer", "client", "router"] = Field("peer", description="Zenoh session mode.")
    listen: list[str] = Field(
        default_factory=list,
        description="Endpoints to listen on, e.g. tcp/0.0.0.0:7447 or tls/0.0.0.0:7447. Empty: loopback "
        "only (a peer on tcp/127.0.0.1 with any free port, a router on tcp/127.0.0.1:7447, a client "
        "none); other boxes can reach this one only through endpoints listed here.",
    )
    connect: list[str] = Field(
        default_factory=list, description="Endpoints to connect to, e.g. tcp/router:7447."
    )
    scouting: bool = Field(False, description="Multicast scouting for peers (off: only the endpoints above).")
    key_prefix: str = Field("occupancy", description="First part of every key: {prefix}/{camera}/count ...")
    publish_video: bool = Field(True, description="Publish H.264 access units on {prefix}/{camera}/video.")
    tls: ZenohTls | None = Field(
        None, description="Certificates for tls/ endpoints (listen and connect); see docs/DAEMON.md."
    )
    config_file: Path | None = Field(
        None,
        description="A zenoh JSON5 configuration file (zenoh's own format) the settings above are applied "
        "over: access_control, transport/auth (user/password), ... ; its mode, endpoints, scouting and "
        "TLS keys are replaced by this section's.",
    )

    @field_validator("key_prefix")
    @classmethod
    def _check_prefix(cls, value: str) -> str:
        if not value or any(c in value for c in "*$?#") or value.startswith("/") or value.endswith("/"):
            raise ValueError("must be a plain key expression without wildcards or leading/trailing '/'")
        return value


HostPatterns = Annotated[list[str], AfterValidator(lambda hosts: [check_host_pattern(h) for h in hosts])]
"""``Host`` names to accept (``allowed_hosts`` of the daemon and the aggregator), each checked."""
Origins = Annotated[list[str], AfterValidator(lambda origins: [check_origin(o) for o in origins])]
"""Browser origins (``allowed_origins``, ``cors_origins``), each checked and normalized."""


class HttpConfig(Section):
    """The HTTP/WebSocket API and the web pages."""

    enabled: bool = Field(True, description="Serve HTTP.")
    host: str = Field("127.0.0.1", description="Address to bind; 0.0.0.0 for every interface.")
    port: int = Field(8080, ge=0, le=65535, description="TCP port; 0 picks a free one.")
    token: SecretStr | None = Field(
        None,
        description="Bearer token for every API route; OCCUPANCY_TOKEN in the environment overrides. "
        "Never printed (shown as **********).",
    )
    open_health: bool = Field(
        True,
        description="Serve /api/v1/health without the token; without it (when a token is set) the "
        "answer is only the status, ok or degraded.",
    )
    open_metrics: bool = Field(False, description="Serve /metrics without the token.")
    allowed_hosts: HostPatterns = Field(
        default_factory=list,
        description="Host header names accepted besides localhost, 127.0.0.1, [::1] and the bound "
        "address (any IP address when bound to 0.0.0.0 or ::), e.g. [occupancy.local, '*.site.example']; "
        "others get 400 (DNS rebinding). '*' accepts any Host: only behind a proxy that checks it.",
    )
    allowed_origins: Origins = Field(
        default_factory=list,
        description="Browser origins allowed on WebSockets and state-changing requests besides the "
        "same-origin pages of the allowed hosts and cors_origins, e.g. [https://dash.example]; '*' any.",
    )
    cors_origins: Origins = Field(
        default_factory=list,
        description="Origins of other sites allowed to read the API (CORS headers); also allowed on "
        "WebSockets.",
    )
    max_video_clients: int = Field(
        32,
        ge=1,
        le=10_000,
        description="Concurrent video WebSocket clients per daemon (past it: close 1013); MJPEG streams "
        "have a cap of the same size of their own (past it: 503).",
    )
    max_event_clients: int = Field(
        256,
        ge=1,
        le=100_000,
        description="Concurrent events WebSocket clients per daemon (past it: close 1013).",
    )
    client_send_timeout_s: float = Field(
        5.0,
        ge=0.1,
        le=300,
        description="A stream client (video, events, MJPEG) that takes no data for this long is closed and "
        "its slot freed: the longest one send may wait, and (Linux) TCP_USER_TIMEOUT on every connection.",
    )
    max_body_bytes: int = Field(65_536, ge=1024, description="Largest request body accepted (413 past it).")
    shutdown_timeout_s: float = Field(
        3.0, gt=0, le=60, description="Grace period for open connections on exit."
    )

    @field_validator("token")
    @classmethod
    def _no_empty_token(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None and not value.get_secret_value().strip():
            return None  # an empty token means none (as an empty OCCUPANCY_TOKEN does)
        return value


DEFAULT_PORTS = {"http": 80, "https": 443}
"""The port of an origin that names none."""

_HOST_NAME = re.compile(r"^(\*\.)?[a-z0-9_]([a-z0-9_-]*[a-z0-9_])?(\.[a-z0-9_]([a-z0-9_-]*[a-z0-9_])?)*$")


def normalize_host(host: str) -> str:
    """``"[::1]"``, ``"::1"`` -> ``"::1"``; names lowercased without a final dot; IPs in canonical form."""
    host = host.strip().lower().rstrip(".")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        return str(ipaddress.ip_address(host))
    except ValueError:
        return host


def check_host_pattern(value: str) -> str:
    """An ``http.allowed_hosts`` entry: ``*``, a name, ``*.domain`` or an IP address; normalised."""
    if value.strip() == "*":
        return "*"
    host = normalize_host(value)
    if ":" in host or _is_ip(host):
        if not _is_ip(host):
            raise ValueError(f"{value!r}: give a host name or an IP address without a port")
        return host
    if not _HOST_NAME.match(host):
        raise ValueError(f"{value!r}: give a host name (or *.domain, or *) without scheme or port")
    return host


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def check_origin(value: str) -> str:
    """A browser origin entry: ``*`` or ``scheme://host[:port]`` (http/https, no path); normalised."""
    text = value.strip()
    if text == "*":
        return "*"
    parts = urlsplit(text.rstrip("/"))
    try:
        port = parts.port
    except ValueError:
        port = None
        bad = True
    else:
        bad = False
    if (
        bad
        or parts.scheme.lower() not in ("http", "https")
        or not parts.hostname
        or parts.path
        or parts.query
        or parts.fragment
        or parts.username is not None
    ):
        raise ValueError(f"{value!r}: an origin is scheme://host[:port] (http or https, no path), or *")
    scheme, host = parts.scheme.lower(), parts.hostname.lower()
    host = f"[{host}]" if ":" in host else host
    shown_port = "" if port is None or port == DEFAULT_PORTS[scheme] else f":{port}"
    return f"{scheme}://{host}{shown_port}"  # as a browser sends it: no default port


class HlsConfig(Section):
    """HLS (``GET /api/v1/cameras/{id}/hls/index.m3u8``): fMP4 segments of the annotated stream."""

    enabled: bool = Field(True, description="Serve HLS for players without Media Source Extensions.")
    segment_s: float = Field(
        1.0,
        ge=0.1,
        le=30,
        title="Segment length",
        description="Shortest segment in seconds; a segment ends at the first keyframe at or after it, so "
        "segments are a whole number of GOPs long (video.gop frames at the camera's rate).",
    )
    part_s: float = Field(
        0.2,
        ge=0,
        le=5,
        title="Partial segment length",
        description="Low-Latency HLS: longest partial segment in seconds (whole frames; parts, preload "
        "hints and blocking playlist reloads); 0 turns LL-HLS off. At most segment_s.",
    )
    playlist_segments: int = Field(
        6, ge=2, le=60, description="Segments listed in the (sliding window) playlist."
    )
    idle_stop_s: float = Field(
        30.0,
        gt=0,
        le=3600,
        description="Stop cutting segments for a camera when no HLS request came for this many seconds.",
    )

    @model_validator(mode="after")
    def _part_fits(self) -> HlsConfig:
        if self.part_s > self.segment_s:
            raise ValueError("part_s must be at most segment_s (or 0: no partial segments)")
        return self


class RtspConfig(Section):
    """The RTSP server (``rtsp://HOST:PORT/{camera}``): GStreamer's gst-rtsp-server in a sidecar process."""

    enabled: bool = Field(False, description="Serve each camera's annotated H.264 over RTSP.")
    host: str | None = Field(None, description="Address to bind; http.host when empty.")
    port: int = Field(8554, ge=0, le=65535, description="TCP port of the RTSP server; 0 picks a free one.")
    user: str = Field(
        "occupancy",
        min_length=1,
        max_length=64,
        pattern=r"^[^:\s]+$",
        description="RTSP user name when a token is set; the password is the HTTP token (http.token).",
    )
    python: str = Field(
        "/usr/bin/python3",
        description="Interpreter with GStreamer's Python bindings (Debian: python3-gi, "
        "gir1.2-gst-rtsp-server-1.0) that runs the RTSP server process.",
    )


class StoreConfig(Section):
    """The SQLite count history."""

    enabled: bool = Field(True, description="Keep a history of counts.")
    retention_days: float = Field(30, gt=0, le=3650, description="Rows older than this are deleted.")
    flush_interval_s: float = Field(1.0, gt=0, le=60, description="Rows are written in one batch this often.")


MQTT_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
"""A Home Assistant node id: letters, digits, ``-`` and ``_`` (HA's rule for discovery topic levels)."""


def _mqtt_topic_prefix(value: str) -> str:
    """A topic prefix of MQTT names: no wildcards, no leading ``$`` or ``/``, no trailing or empty level."""
    if (
        not value
        or any(c in value for c in "+#\x00")
        or value.startswith(("/", "$"))
        or value.endswith("/")
        or "//" in value
    ):
        raise ValueError("must be a plain MQTT topic: no + or #, no leading $ or /, no empty level")
    return value


class MqttConfig(Section):
    """MQTT publishing: counts, states and events per camera, Home Assistant discovery (docs/MQTT.md)."""

    enabled: bool = Field(False, description="Publish over MQTT (or: occupancy serve --mqtt HOST:PORT).")
    host: str = Field("127.0.0.1", min_length=1, description="The broker's host name or IP address.")
    port: int | None = Field(
        None, ge=1, le=65535, description="The broker's TCP port; empty: 1883, or 8883 with TLS."
    )
    client_id: str | None = Field(
        None,
        min_length=1,
        max_length=128,
        description="MQTT client id, unique on the broker; empty: the node id (node_id).",
    )
    username: str | None = Field(None, min_length=1, description="User name to log in to the broker.")
    password_file: Path | None = Field(
        None,
        description="File whose first line is the broker password (needs username); read at each "
        "connect, never printed or logged.",
    )
    keepalive_s: int = Field(
        60,
        ge=5,
        le=3600,
        description="Seconds between keep-alive pings; the broker sends the last will "
        "(offline) when about 1.5 times this passes without a word.",
    )
    tls: bool = Field(
        False, description="Connect with TLS (on by itself when tls_ca_certs or tls_client_cert is set)."
    )
    tls_ca_certs: Path | None = Field(
        None,
        description="CA certificate(s) (PEM) the broker's certificate must be signed by; empty: the "
        "system's CAs.",
    )
    tls_client_cert: Path | None = Field(
        None, description="This box's client certificate (PEM), for brokers that require one."
    )
    tls_client_key: Path | None = Field(
        None, description="The private key of tls_client_cert (PEM, without a passphrase)."
    )
    tls_insecure: bool = Field(
        False,
        description="Accept a broker certificate that does not name the host (the CA check stays); "
        "refused without TLS. Only for a broker reached by an address its certificate does not list.",
    )
    base_topic: Annotated[str, AfterValidator(_mqtt_topic_prefix)] = Field(
        "occupancy",
        description="First level(s) of every topic: {base_topic}/status, {base_topic}/{camera}/count ... "
        "(no + or #, no leading $ or /, no empty level).",
    )
    discovery: bool = Field(
        True, description="Home Assistant MQTT discovery: one device per camera, re-sent when HA starts."
    )
    discovery_prefix: Annotated[str, AfterValidator(_mqtt_topic_prefix)] = Field(
        "homeassistant",
        description="Home Assistant's discovery prefix (its birth message is {prefix}/status); checked as base_topic.",
    )
    node_id: str | None = Field(
        None,
        pattern=MQTT_ID.pattern,
        description="This box in Home Assistant: devices {node_id}_{camera}, unique ids "
        "{node_id}_{camera}_...; empty: base_topic with '/' as '_'. Boxes sharing a broker need their "
        "own base_topic (or node_id).",
    )
    outbox: int = Field(
        1000,
        ge=10,
        le=1_000_000,
        description="Events (line crossings, zone visits) kept while the broker is slow or away; past it the "
        "oldest are dropped and counted in /metrics. Retained states keep only their latest value.",
    )
    reconnect_min_s: float = Field(
        1.0, gt=0, le=60, description="First delay before reconnecting (at most reconnect_max_s)."
    )
    reconnect_max_s: float = Field(30.0, gt=0, le=3600, description="Longest delay between reconnects.")

    @model_validator(mode="after")
    def _consistent(self) -> MqttConfig:
        if self.password_file is not None and self.username is None:
            raise located_error(("mqtt", "password_file"), "password_file needs username")
        if (self.tls_client_cert is None) != (self.tls_client_key is None):
            given = "tls_client_cert" if self.tls_client_key is None else "tls_client_key"
            raise located_error(("mqtt", given), "tls_client_cert and tls_client_key go together")
        if self.tls_insecure and not self.uses_tls:
            raise located_error(("mqtt", "tls_insecure"), "tls_insecure applies to TLS only (set tls: true)")
        if self.reconnect_min_s > self.reconnect_max_s:
            raise located_error(("mqtt", "reconnect_min_s"), "must be at most reconnect_max_s")
        return self

    @property
    def uses_tls(self) -> bool:
        """TLS is on: ``tls``, or a CA or client certificate is given."""
        return self.tls or self.tls_ca_certs is not None or self.tls_client_cert is not None

    @property
    def broker_port(self) -> int:
        """``port``, else 8883 with TLS and 1883 without."""
        return self.port if self.port is not None else 8883 if self.uses_tls else 1883

    @property
    def broker_url(self) -> str:
        """``mqtt://host:port`` or ``mqtts://host:port`` (for logs and health; never credentials)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{'mqtts' if self.uses_tls else 'mqtt'}://{host}:{self.broker_port}"

    @property
    def node(self) -> str:
        """``node_id``, else ``base_topic`` with ``/`` as ``_`` and other characters HA refuses dropped."""
        if self.node_id is not None:
            return self.node_id
        return re.sub(r"[^A-Za-z0-9_-]", "", self.base_topic.replace("/", "_"))[:64] or "occupancy"

    @property
    def client(self) -> str:
        """``client_id``, else the node id."""
        return self.client_id or self.node


class DaemonConfig(Section):
    """The whole file."""

    cameras: list[CameraConfig] = Field(default_factory=list, description="The cameras; ids must be unique.")
    model: ModelConfig = Field(default_factory=ModelConfig, description="The detector.")
    video: VideoConfig = Field(default_factory=VideoConfig, description="The annotated output stream.")
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig, description="Zenoh publishing.")
    http: HttpConfig = Field(default_factory=HttpConfig, description="HTTP API and web pages.")
    store: StoreConfig = Field(default_factory=StoreConfig, description="Count history.")
    hls: HlsConfig = Field(default_factory=HlsConfig, description="HLS output.")
    rtsp: RtspConfig = Field(default_factory=RtspConfig, description="RTSP output.")
    mqtt: MqttConfig = Field(default_factory=MqttConfig, description="MQTT and Home Assistant discovery.")
    data_dir: Path = Field(Path("./occupancy-data"), description="Writable folder for the history database.")
    log_level: Literal["debug", "info", "warning", "error"] = Field("info", description="Log verbosity.")
    adaptation_slots: int = Field(
        1,
        ge=1,
        le=64,
        description="Adaptation processes that may run at once; the other cameras wait their turn (each "
        "takes a core at niceness 19 for adaptation.minutes).",
    )
    frame_path_nice: int = Field(
        5,
        ge=0,
        le=19,
        description="Niceness added to the decode and encode threads so that, when the CPU is short, "
        "the detector (the counts) gets it first; 0 treats them alike.",
    )

    @field_validator("cameras")
    @classmethod
    def _unique_ids(cls, cameras: list[CameraConfig]) -> list[CameraConfig]:
        seen: set[str] = set()
        for cam in cameras:
            if cam.id in seen:
                raise ValueError(f"camera id {cam.id!r} appears twice")
            seen.add(cam.id)
        return cameras

    def adapts(self, camera: CameraConfig) -> bool:
        """Whether ``camera`` adapts in the background: its ``adaptation.enabled``, or when empty
        whether the detector is auto."""
        enabled = camera.adaptation.enabled
        return self.model.detector == "auto" if enabled is None else enabled

    @model_validator(mode="after")
    def _adaptation_needs_sarm(self) -> DaemonConfig:
        if self.model.detector == "teacher":
            for cam in self.cameras:
                if cam.adaptation.enabled and cam.weights is None:
                    raise located_error(
                        ("cameras", self.cameras.index(cam), "adaptation", "enabled"),
                        "adaptation fine-tunes SARM weights, and detector: teacher runs none "
                        "(give the camera its own weights, or use detector: sarm)",
                    )
        return self
