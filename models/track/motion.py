"""A motion model for people seen by a ceiling fisheye camera.

Under an overhead fisheye lens a person walking at a steady pace moves many pixels per frame near the
image centre (right under the camera) and few near the rim, where the lens squeezes the floor. A
constant-velocity Kalman filter in image coordinates therefore gets a process noise that scales with
the distance from the principal point: large near the centre (speed changes quickly in pixels), small
at the rim. The box's orientation follows the polar angle about the centre (boxes in fisheye images
point radially), so the predicted box is the last box turned by the change of its centre's polar angle.

State per track: ``[x, y, vx, vy]`` in pixels and pixels per frame. The process and measurement noise
are isotropic, so x and y have the same ``[2, 2]`` covariance ``[[var(pos), cov], [cov, var(vel)]]``;
every operation here works on all tracks at once (``[T, ...]`` arrays).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray


@dataclass(frozen=True)
class FisheyeMotion:
    """Noise settings of the fisheye constant-velocity filter.

    Attributes:
        centre: principal point ``(x, y)`` in pixels (the image centre unless known).
        radius: image-circle radius in pixels (distance from ``centre`` where the rim is).
        accel_px: standard deviation of the acceleration at the centre, pixels per frame^2.
        rim_scale: the acceleration noise at the rim as a share of that at the centre (0 to 1).
        measure_px: standard deviation of a detection's centre, pixels (also scaled towards the rim).
        init_speed_px: standard deviation of a new track's unknown speed, pixels per frame.
    """

    centre: tuple[float, float] = (304.0, 304.0)
    radius: float = 304.0
    accel_px: float = 0.7
    rim_scale: float = 0.35
    measure_px: float = 3.0
    init_speed_px: float = 6.0

    def scale(self, xy: Array) -> Array:
        """Noise scale at ``[T, 2]`` pixel positions -> ``[T]``: 1 at the centre, ``rim_scale`` at the rim."""
        r = np.hypot(xy[:, 0] - self.centre[0], xy[:, 1] - self.centre[1]) / max(self.radius, 1e-6)
        r = np.clip(r, 0.0, 1.0)
        return self.rim_scale + (1.0 - self.rim_scale) * (1.0 - r * r)

    def initiate(self, xy: Array) -> tuple[Array, Array]:
        """New tracks at ``[T, 2]`` measured centres -> states ``[T, 4]`` and covariances ``[T, 2, 2]``."""
        mean = np.concatenate([xy, np.zeros_like(xy)], axis=1)
        s = self.scale(xy)
        cov = np.zeros((len(xy), 2, 2))
        cov[:, 0, 0] = (2 * self.measure_px * s) ** 2
        cov[:, 1, 1] = (self.init_speed_px * s) ** 2
        return mean, cov

    def predict(self, mean: Array, cov: Array, steps: Array | None = None) -> tuple[Array, Array]:
        """Move ``[T, 4]`` states and ``[T, 2, 2]`` covariances on by ``steps`` ``[T]`` frames (default 1)."""
        n = len(mean)
        dt = np.ones(n) if steps is None else np.asarray(steps, dtype=np.float64)
        mean = mean.copy()
        mean[:, :2] += mean[:, 2:] * dt[:, None]
        q = (self.accel_px * self.scale(mean[:, :2])) ** 2
        p00, p01, p11 = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
        out = np.empty_like(cov)
        # F P F^T with F = [[1, dt], [0, 1]], plus the white-acceleration Q
        out[:, 0, 0] = p00 + 2 * dt * p01 + dt * dt * p11 + q * dt**4 / 4
        out[:, 0, 1] = p01 + dt * p11 + q * dt**3 / 2
        out[:, 1, 0] = out[:, 0, 1]
        out[:, 1, 1] = p11 + q * dt * dt
        return mean, out

    def update(self, mean: Array, cov: Array, xy: Array) -> tuple[Array, Array]:
        """Correct ``[T, 4]`` states with measured ``[T, 2]`` centres -> updated states and covariances."""
        r = (self.measure_px * self.scale(xy)) ** 2
        p00, p01, p11 = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
        s = p00 + r
        k0, k1 = p00 / s, p01 / s  # Kalman gain for [pos, vel]
        innovation = xy - mean[:, :2]  # [T, 2]
        mean = mean.copy()
        mean[:, :2] += k0[:, None] * innovation
        mean[:, 2:] += k1[:, None] * innovation
        out = np.empty_like(cov)
        out[:, 0, 0] = (1 - k0) * p00
        out[:, 0, 1] = (1 - k0) * p01
        out[:, 1, 0] = out[:, 0, 1]
        out[:, 1, 1] = p11 - k1 * p01
        return mean, out

    def position_std(self, cov: Array) -> Array:
        """Standard deviation of the predicted position, pixels: ``[T, 2, 2]`` -> ``[T]``."""
        return np.sqrt(np.maximum(cov[:, 0, 0], 0.0))

    def turn(self, old_xy: Array, new_xy: Array) -> Array:
        """Change of polar angle about the centre from ``[T, 2]`` to ``[T, 2]`` -> ``[T]`` degrees
        clockwise (image y points down, so a positive atan2 step is clockwise on screen)."""
        cx, cy = self.centre
        a0 = np.arctan2(old_xy[:, 1] - cy, old_xy[:, 0] - cx)
        a1 = np.arctan2(new_xy[:, 1] - cy, new_xy[:, 0] - cx)
        d = np.degrees(a1 - a0)
        return (d + 180.0) % 360.0 - 180.0
