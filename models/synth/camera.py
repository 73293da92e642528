"""The ceiling fisheye camera: a true fisheye projection (equidistant or equisolid) of world points.

World frame: metres, ``X``/``Y`` on the floor, ``Z`` up, floor at ``Z = 0``. Camera frame: ``x`` to the
image's right, ``y`` down the image, ``z`` along the optical axis (down at zero tilt). A ray at angle
``theta`` (radians) from the optical axis lands at radius ``r(theta)`` pixels from the principal point:

* equidistant: ``r = f * theta``
* equisolid:   ``r = 2 f sin(theta / 2)``

The image disc (radius ``disc_radius`` px) is the circle of rays with ``theta <= fov / 2``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

ProjectionModel = Literal["equidistant", "equisolid"]
PROJECTION_MODELS: tuple[ProjectionModel, ...] = ("equidistant", "equisolid")


def rotation_matrix(yaw: float, tilt_x: float, tilt_y: float) -> np.ndarray:
    """World-from-camera rotation ``[3, 3]`` (columns: the camera's x, y, z axes in world coordinates).

    Args:
        yaw: turn of the camera about the world's vertical axis, radians.
        tilt_x, tilt_y: small tilts of the optical axis away from straight down, radians.
    """
    # Straight down: x_c = +X, y_c = -Y, z_c = -Z (right-handed).
    base = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]).T
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    cx, sx = math.cos(tilt_x), math.sin(tilt_x)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ct, st = math.cos(tilt_y), math.sin(tilt_y)
    ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    return rz @ rx @ ry @ base


@dataclass
class FisheyeCamera:
    """A fisheye camera at ``position`` (metres) with rotation ``rotation`` (world-from-camera, [3, 3]).

    ``focal`` is in pixels per radian (equidistant) or the equisolid ``f``; ``centre`` is the principal
    point in pixels; images are ``width`` x ``height`` pixels.
    """

    width: int
    height: int
    focal: float
    centre: tuple[float, float]
    model: ProjectionModel = "equidistant"
    fov_deg: float = 190.0
    position: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 3.0]))
    rotation: np.ndarray = field(default_factory=lambda: rotation_matrix(0.0, 0.0, 0.0))

    @classmethod
    def for_disc(
        cls,
        size: int,
        *,
        disc_radius: float,
        fov_deg: float,
        model: ProjectionModel = "equidistant",
        position: np.ndarray | None = None,
        rotation: np.ndarray | None = None,
    ) -> FisheyeCamera:
        """A square ``size`` x ``size`` camera whose ``fov_deg`` field of view fills a disc of
        ``disc_radius`` pixels about the image centre."""
        theta_max = math.radians(fov_deg) / 2
        if model == "equidistant":
            focal = disc_radius / theta_max
        elif model == "equisolid":
            focal = disc_radius / (2 * math.sin(theta_max / 2))
        else:
            raise ValueError(f"unknown fisheye model {model!r}; expected one of {PROJECTION_MODELS}")
        return cls(
            width=size,
            height=size,
            focal=focal,
            centre=(size / 2, size / 2),
            model=model,
            fov_deg=fov_deg,
            position=np.array([0.0, 0.0, 3.0]) if position is None else np.asarray(position, float),
            rotation=rotation_matrix(0, 0, 0) if rotation is None else np.asarray(rotation, float),
        )

    @property
    def theta_max(self) -> float:
        """Half the field of view, radians."""
        return math.radians(self.fov_deg) / 2

    @property
    def disc_radius(self) -> float:
        """Radius in pixels of the image disc (the rays at ``theta_max``)."""
        return float(self.radius_of(np.array(self.theta_max)))

    def radius_of(self, theta: np.ndarray) -> np.ndarray:
        """Image radius in pixels of rays at ``theta`` radians from the axis (any shape)."""
        if self.model == "equidistant":
            return self.focal * theta
        return 2 * self.focal * np.sin(theta / 2)

    def theta_of(self, radius: np.ndarray) -> np.ndarray:
        """Inverse of ``radius_of``: angle from the axis (radians) of pixels at ``radius`` px."""
        if self.model == "equidistant":
            return radius / self.focal
        return 2 * np.arcsin(np.clip(radius / (2 * self.focal), -1.0, 1.0))

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points ``[..., 3]`` (m) -> camera-frame coordinates ``[..., 3]`` (m)."""
        return (points - self.position) @ self.rotation

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project world points ``[..., 3]`` (metres).

        Returns:
            ``uv [..., 2]`` pixel coordinates, ``depth [...]`` distance from the camera in metres,
            ``theta [...]`` angle from the optical axis in radians.
        """
        p = self.to_camera(points)
        rho = np.hypot(p[..., 0], p[..., 1])
        theta = np.arctan2(rho, p[..., 2])
        r = self.radius_of(theta)
        scale = r / np.maximum(rho, 1e-12)
        uv = np.empty((*p.shape[:-1], 2), dtype=np.float64)
        uv[..., 0] = self.centre[0] + p[..., 0] * scale
        uv[..., 1] = self.centre[1] + p[..., 1] * scale
        depth = np.sqrt(rho * rho + p[..., 2] * p[..., 2])
        return uv, depth, theta

    def pixel_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """World ray directions through every pixel centre.

        Returns:
            ``dirs [H, W, 3]`` unit vectors (float32) and ``inside [H, W]`` bool: the pixel lies in the
            image disc (``theta <= theta_max``).
        """
        dx, dy, r = _pixel_grid(self.width, self.height, self.centre[0], self.centre[1])
        theta = self.theta_of(r).astype(np.float32)
        inside = r <= self.disc_radius
        k = np.sin(theta) / np.maximum(r, 1e-6)
        dirs = np.stack(self._world_rays(dx * k, dy * k, np.cos(theta)), axis=-1)
        return dirs, inside

    def pixel_ray_components(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``pixel_rays`` as three contiguous ``[H, W]`` float32 arrays (world x, y, z) and ``inside``."""
        dx, dy, r = _pixel_grid(self.width, self.height, self.centre[0], self.centre[1])
        theta = self.theta_of(r).astype(np.float32)
        k = np.sin(theta) / np.maximum(r, np.float32(1e-6))
        wx, wy, wz = self._world_rays(dx * k, dy * k, np.cos(theta))
        return wx, wy, wz, r <= self.disc_radius

    def _world_rays(
        self, x: np.ndarray, y: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Camera-frame ray components ``[H, W]`` -> world-frame components."""
        rot = self.rotation.astype(np.float32)
        wx, wy, wz = (rot[i, 0] * x + rot[i, 1] * y + rot[i, 2] * z for i in range(3))
        return wx, wy, wz


@functools.lru_cache(maxsize=4)
def _pixel_grid(width: int, height: int, cx: float, cy: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel-centre offsets from the principal point ``dx, dy [H, W]`` and their radius (float32)."""
    xs = np.arange(width, dtype=np.float32) + 0.5 - np.float32(cx)
    ys = np.arange(height, dtype=np.float32) + 0.5 - np.float32(cy)
    dx, dy = np.meshgrid(xs, ys)
    r = np.hypot(dx, dy)
    for a in (dx, dy, r):
        a.flags.writeable = False
    return dx, dy, r


def pixel_radius(width: int, height: int, cx: float, cy: float) -> np.ndarray:
    """Distance ``[H, W]`` float32 (read-only, cached) of every pixel centre from ``(cx, cy)``."""
    return _pixel_grid(width, height, cx, cy)[2]
