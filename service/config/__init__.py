"""The daemon's configuration: a YAML file validated by pydantic, overridden by command-line flags."""

from service.config.model import (
    CameraConfig,
    CircleRoi,
    DaemonConfig,
    HttpConfig,
    ModelConfig,
    PolygonRoi,
    StoreConfig,
    VideoConfig,
    ZenohConfig,
)

__all__ = [
    "CameraConfig",
    "CircleRoi",
    "DaemonConfig",
    "HttpConfig",
    "ModelConfig",
    "PolygonRoi",
    "StoreConfig",
    "VideoConfig",
    "ZenohConfig",
]
