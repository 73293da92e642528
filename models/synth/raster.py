"""Painter's-algorithm rasterisation of quad soups through the fisheye camera, and the ground-truth
boxes of projected bodies."""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from models.boxes import radial_angle
from models.synth.camera import FisheyeCamera
from models.synth.lighting import Lights, shade
from models.synth.mesh import QuadSoup

SHIFT = 4  # sub-pixel bits for cv2 polygon filling
_ONE = 1 << SHIFT


def draw_quads(
    img: np.ndarray, soup: QuadSoup, cam: FisheyeCamera, lights: Lights, with_ids: bool = False
) -> None:
    """Shade and draw the camera-facing quads of ``soup`` into ``img`` far to near.

    Args:
        img: ``[H, W, 3]`` float32 radiance, drawn into in place; with ``with_ids`` ``[H, W, 4]``
            whose last channel receives each drawn quad's ``owner`` (one fill writes both).
        soup: the quads (world frame).
        cam: the camera.
        lights: the scene light.
    """
    if not len(soup):
        return
    centres = soup.verts.mean(axis=1)
    view = centres - cam.position
    facing = np.einsum("ij,ij->i", soup.normals, view) < 0
    uv, _, theta = cam.project(soup.verts[facing])
    keep = (theta.min(axis=1) < cam.theta_max + 0.05) & (theta.max(axis=1) < math.pi * 0.97)
    idx = np.flatnonzero(facing)[keep]
    uv = uv[keep]
    dist = np.einsum("ij,ij->i", view[idx], view[idx])
    light = shade(centres[idx], soup.normals[idx], lights)
    colour = soup.albedo[idx] * light + soup.emission[idx, None]
    if with_ids:
        colour = np.concatenate([colour, soup.owner[idx, None].astype(np.float32)], axis=1)
    order = np.argsort(-dist, kind="stable")
    pts = np.round(uv[order] * _ONE).astype(np.int32)
    cols = colour[order].astype(np.float64).tolist()
    fill = cv2.fillConvexPoly
    line = cv2.LINE_8
    for p, c in zip(pts, cols, strict=True):
        fill(img, p, c, line, SHIFT)


def draw_blob_shadows(
    img: np.ndarray, cam: FisheyeCamera, centres: list[tuple[float, float, float]], strength: float
) -> None:
    """Darken soft elliptic contact shadows on the floor around ``(x, y, radius)`` places (m)."""
    if not centres:
        return
    h, w = img.shape[:2]
    scale = 0.25
    mask: np.ndarray = np.zeros((max(1, int(h * scale)), max(1, int(w * scale))), np.float32)
    ang = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    for x, y, r in centres:
        ring = np.stack([x + r * np.cos(ang), y + r * np.sin(ang), np.zeros_like(ang)], axis=1)
        uv, _, theta = cam.project(ring)
        if theta.max() > cam.theta_max:
            continue
        cv2.fillPoly(mask, [np.round(uv * scale * _ONE).astype(np.int32)], 1.0, cv2.LINE_8, SHIFT)
    mask = cv2.GaussianBlur(mask, (0, 0), max(1.0, 3.0 * w / 608 * scale * 4))
    mask = cv2.resize(mask, (w, h), interpolation=cv2.INTER_LINEAR)
    img *= (1 - strength * mask)[..., None]


def body_boxes(points: list[np.ndarray], cam: FisheyeCamera, iterations: int = 3) -> np.ndarray:
    """CEPDOF ground truth: the radial rotated box around each person's projected surface points.

    Args:
        points: per person, ``[M, 3]`` surface sample points (m, world frame).
        cam: the camera.

    Returns:
        ``[N, 5]`` float32 boxes ``[cx, cy, w, h, deg]``: the angle is ``radial_angle`` of the box
        centre about the principal point (``h`` runs radially, along the body), and the box is the
        tightest one at that angle around the points (clipped to the image disc).
    """
    out = np.zeros((len(points), 5), np.float32)
    cx0, cy0 = cam.centre
    rad = cam.disc_radius
    for i, pts in enumerate(points):
        uv, _, _ = cam.project(pts)
        d = uv - np.array([cx0, cy0])
        r = np.hypot(d[:, 0], d[:, 1])
        over = r > rad
        if np.any(over):
            uv[over] = np.array([cx0, cy0]) + d[over] * (rad / r[over])[:, None]
        centre = (uv.min(axis=0) + uv.max(axis=0)) / 2
        ang, size = 0.0, (0.0, 0.0)
        for _ in range(iterations):
            # the angle of the current centre, then the tightest box at that angle (it encloses all)
            ang = float(radial_angle(torch.tensor(centre[0]), torch.tensor(centre[1]), cx0, cy0))
            a = math.radians(ang)
            w_dir = np.array([math.cos(a), math.sin(a)])
            h_dir = np.array([-math.sin(a), math.cos(a)])
            rel = uv - centre
            pw, ph = rel @ w_dir, rel @ h_dir
            mid_w, mid_h = (pw.min() + pw.max()) / 2, (ph.min() + ph.max()) / 2
            centre = centre + w_dir * mid_w + h_dir * mid_h
            size = (float(pw.max() - pw.min()), float(ph.max() - ph.min()))
        out[i] = (centre[0], centre[1], size[0], size[1], ang)
    return out
