"""The fisheye projection's geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.synth.camera import FisheyeCamera, rotation_matrix


def _camera(model: str, fov: float = 190.0, size: int = 608, radius: float = 300.0) -> FisheyeCamera:
    return FisheyeCamera.for_disc(size, disc_radius=radius, fov_deg=fov, model=model,  # type: ignore[arg-type]
                                  position=np.array([0.4, -0.3, 3.0]))  # fmt: skip


@pytest.mark.parametrize("model", ["equidistant", "equisolid"])
def test_point_straight_below_lands_at_the_centre(model: str) -> None:
    cam = _camera(model)
    uv, depth, theta = cam.project(np.array([[0.4, -0.3, 0.0], [0.4, -0.3, 1.7]]))
    np.testing.assert_allclose(uv, [[304.0, 304.0], [304.0, 304.0]], atol=1e-9)
    np.testing.assert_allclose(depth, [3.0, 1.3])
    np.testing.assert_allclose(theta, [0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("model", ["equidistant", "equisolid"])
@pytest.mark.parametrize("theta_deg", [5.0, 30.0, 60.0, 89.0, 95.0])
@pytest.mark.parametrize("azimuth_deg", [0.0, 37.0, 200.0])
def test_radius_follows_the_model(model: str, theta_deg: float, azimuth_deg: float) -> None:
    cam = _camera(model)
    theta, phi = math.radians(theta_deg), math.radians(azimuth_deg)
    # a point at angle theta from the optical axis (straight down), 2 m away
    direction = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), -math.cos(theta)])
    uv, _, got_theta = cam.project(cam.position + 2.0 * direction)
    r = math.hypot(uv[0] - 304.0, uv[1] - 304.0)
    expected = cam.focal * theta if model == "equidistant" else 2 * cam.focal * math.sin(theta / 2)
    assert got_theta == pytest.approx(theta)
    assert r == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("model", ["equidistant", "equisolid"])
def test_field_of_view_fills_the_disc(model: str) -> None:
    cam = _camera(model, fov=200.0, radius=290.0)
    assert cam.disc_radius == pytest.approx(290.0)
    assert float(cam.radius_of(np.array(math.radians(100.0)))) == pytest.approx(290.0)


@pytest.mark.parametrize("model", ["equidistant", "equisolid"])
def test_pixel_rays_project_back_to_their_pixels(model: str) -> None:
    rot = rotation_matrix(0.7, math.radians(2.0), math.radians(-1.5))
    cam = FisheyeCamera.for_disc(64, disc_radius=31.0, fov_deg=185.0, model=model, rotation=rot)  # type: ignore[arg-type]
    dirs, inside = cam.pixel_rays()
    assert inside[32, 32] and not inside[0, 0]
    ys, xs = np.nonzero(inside)
    uv, _, _ = cam.project(cam.position + dirs[ys, xs].astype(np.float64))
    np.testing.assert_allclose(uv[:, 0], xs + 0.5, atol=2e-3)
    np.testing.assert_allclose(uv[:, 1], ys + 0.5, atol=2e-3)
