"""Tracks on the annotated video: each track's id by its box, a short trail of its recent centres,
the camera's counting lines with their in/out totals and its zones with their counts."""

from __future__ import annotations

import cv2
import numpy as np

from service.config.model import CameraConfig, CircleZone
from service.pipeline.annotate import Placement
from service.pipeline.detect import Overlay

TRAIL = (255, 200, 0)
LINE = (0, 200, 255)
ZONE = (255, 0, 200)


def _px(x: float, y: float, p: Placement) -> tuple[int, int]:
    return round(x * p.scale + p.dx), round(y * p.scale + p.dy)


def draw_tracks(
    out: np.ndarray, placement: Placement, overlay: Overlay | None, camera: CameraConfig
) -> np.ndarray:
    """Draw in place on the ``[H, W, 3]`` BGR output frame (and return it); original pixels are
    mapped through ``placement``. Nothing is drawn for a camera without tracking results."""
    thickness = max(1, round(out.shape[0] / 400))
    font = max(0.35, out.shape[0] / 1800)
    track = overlay.track if overlay is not None else None
    totals = track.totals if track is not None else {}
    counts = {z.zone: z.count for z in track.zones} if track is not None else {}
    for line in camera.lines:
        a, b = _px(*line.points[0], placement), _px(*line.points[1], placement)
        cv2.line(out, a, b, LINE, thickness + 1, cv2.LINE_AA)
        n_in, n_out = totals.get(line.id, (0, 0))
        cv2.putText(
            out,
            f"{line.id} in {n_in} out {n_out}",
            a,
            cv2.FONT_HERSHEY_SIMPLEX,
            font,
            LINE,
            thickness,
            cv2.LINE_AA,
        )
    for zone in camera.zones:
        if isinstance(zone, CircleZone):
            centre = _px(zone.cx, zone.cy, placement)
            cv2.circle(out, centre, round(zone.r * placement.scale), ZONE, thickness, cv2.LINE_AA)
            anchor = centre
        else:
            pts = np.array([_px(x, y, placement) for x, y in zone.points], dtype=np.int32)
            cv2.polylines(out, [pts], True, ZONE, thickness, cv2.LINE_AA)
            anchor = (int(pts[:, 0].min()), int(pts[:, 1].min()))
        label = f"{zone.id}: {counts.get(zone.id, 0)}"
        cv2.putText(out, label, anchor, cv2.FONT_HERSHEY_SIMPLEX, font, ZONE, thickness, cv2.LINE_AA)
    if overlay is None or overlay.track_ids is None:
        return out
    for _tid, points in overlay.trails:
        if len(points) > 1:
            pts = np.array([_px(x, y, placement) for x, y in points], dtype=np.int32)
            cv2.polylines(out, [pts], False, TRAIL, thickness, cv2.LINE_AA)
    for box, tid in zip(overlay.boxes, overlay.track_ids.tolist(), strict=True):
        if tid > 0:
            org = _px(float(box[0]), float(box[1]), placement)
            cv2.putText(
                out, str(tid), org, cv2.FONT_HERSHEY_SIMPLEX, font, (0, 0, 0), thickness + 2, cv2.LINE_AA
            )
            cv2.putText(
                out, str(tid), org, cv2.FONT_HERSHEY_SIMPLEX, font, (255, 255, 255), thickness, cv2.LINE_AA
            )
    return out
