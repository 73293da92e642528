"""Whether a camera's zones and counting lines lie inside its frame, once the frame size is known.

The configuration alone only knows that coordinates are not negative; ``occupancy config check``
learns a camera's frame size (a file's decoded frame, an image sequence's first image, a live
stream's frame with ``--probe-live``) and asks :func:`outside_frame`. A point on
the frame's edge (``x == width``) is inside: a zone may cover the whole frame.
"""

from __future__ import annotations

from dataclasses import dataclass

from service.config.model import CameraConfig, CircleZone


@dataclass(frozen=True)
class OutsideFrame:
    """The first zone or line point outside the frame: ``loc`` its path in the configuration
    (``("zones", 1, "points", 2)``, relative to the camera) and a one-line ``reason``."""

    loc: tuple[str | int, ...]
    reason: str


def _outside(x: float, y: float, width: int, height: int) -> bool:
    return not (0 <= x <= width and 0 <= y <= height)


def outside_frame(camera: CameraConfig, width: int, height: int) -> OutsideFrame | None:
    """The first zone point, circle centre or line end of ``camera`` outside ``width`` x ``height``
    pixels (the camera's original frame), or None when all lie inside."""
    size = f"the {width}x{height} frame"
    for i, zone in enumerate(camera.zones):
        if isinstance(zone, CircleZone):
            if _outside(zone.cx, zone.cy, width, height):
                reason = f"zone {zone.id!r}: centre [{zone.cx:g}, {zone.cy:g}] is outside {size}"
                return OutsideFrame(("zones", i, "cx" if not 0 <= zone.cx <= width else "cy"), reason)
            continue
        for k, (x, y) in enumerate(zone.points):
            if _outside(x, y, width, height):
                reason = f"zone {zone.id!r}: point [{x:g}, {y:g}] is outside {size}"
                return OutsideFrame(("zones", i, "points", k), reason)
    for i, line in enumerate(camera.lines):
        for k, (x, y) in enumerate(line.points):
            if _outside(x, y, width, height):
                reason = f"line {line.id!r}: end [{x:g}, {y:g}] is outside {size}"
                return OutsideFrame(("lines", i, "points", k), reason)
    return None
