"""Tracking by detection of rotated person boxes, door lines with in/out counts, zones with dwell.

``Tracker(TrackerConfig.for_image(w, h)).update(boxes [N, 5], scores [N])`` -> each box's track id;
``LineCounter(Line(...)).update(ids, centres)`` -> crossings; ``ZoneCounter(Zone(...)).update(ids,
centres, time_s)`` -> count and dwell; ``mot_metrics(gt, dt)`` -> MOTA, IDF1, ID switches
(motmetrics); ``box_colours(image, boxes)`` -> colour descriptors for ``update``'s appearance cue. Boxes are ``[cx, cy, w, h, degrees clockwise]`` in pixels. Pure arithmetic, no I/O.
"""

from __future__ import annotations

from models.track.appearance import box_colours, colour_distance
from models.track.counting import Crossing, Line, LineCounter, Visit, Zone, ZoneCounter, ZoneState
from models.track.evaluate import MotMetrics, mot_metrics
from models.track.motion import FisheyeMotion
from models.track.tracker import Track, Tracker, TrackerConfig, TrackResult, tracker_thresholds

__all__ = [
    "Crossing",
    "FisheyeMotion",
    "Line",
    "LineCounter",
    "MotMetrics",
    "Track",
    "TrackResult",
    "Tracker",
    "TrackerConfig",
    "Visit",
    "Zone",
    "ZoneCounter",
    "ZoneState",
    "box_colours",
    "colour_distance",
    "mot_metrics",
    "tracker_thresholds",
]
