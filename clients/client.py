"""The Python client in one import: HTTP/WebSocket (:class:`OccupancyClient`) and Zenoh
(:class:`ZenohOccupancyClient`), their typed results and :class:`ClientError`.

    from clients.client import OccupancyClient, ZenohOccupancyClient
"""

from __future__ import annotations

from clients.http_client import EventStream, OccupancyClient, VideoStream
from clients.results import (
    Camera,
    ClientError,
    Count,
    CountEvent,
    Detection,
    Detections,
    Event,
    History,
    HistoryPoint,
    StatusEvent,
    VideoInfo,
    VideoSample,
)
from clients.zenoh_client import Subscription, VideoSubscription, ZenohOccupancyClient

__all__ = [
    "Camera",
    "ClientError",
    "Count",
    "CountEvent",
    "Detection",
    "Detections",
    "Event",
    "EventStream",
    "History",
    "HistoryPoint",
    "OccupancyClient",
    "StatusEvent",
    "Subscription",
    "VideoInfo",
    "VideoSample",
    "VideoStream",
    "VideoSubscription",
    "ZenohOccupancyClient",
]
