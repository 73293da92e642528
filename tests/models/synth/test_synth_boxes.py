"""Ground-truth boxes: they enclose the projected bodies, point radially and run along the body."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from models.boxes import angle_difference, radial_angle
from models.synth import body as bd
from models.synth.camera import PROJECTION_MODELS, FisheyeCamera, ProjectionModel
from models.synth.raster import body_boxes
from models.synth.scene import SceneConfig, SceneRenderer


def _inside_box(points_uv: np.ndarray, box: np.ndarray, tol: float) -> np.ndarray:
    cx, cy, w, h, deg = box
    a = math.radians(deg)
    rel = points_uv - np.array([cx, cy])
    pw = rel @ np.array([math.cos(a), math.sin(a)])
    ph = rel @ np.array([-math.sin(a), math.cos(a)])
    return (np.abs(pw) <= w / 2 + tol) & (np.abs(ph) <= h / 2 + tol)


def _standing_person_points(x: float, y: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    specs = bd.new_specs()
    bd.add_person(
        specs,
        bd.sample_appearance(rng),
        bd.make_pose("standing", rng),
        x,
        y,
        float(rng.uniform(0, 6.28)),
        owner=1,
    )
    soup = bd.capsule_soup(specs, rng)
    return soup.verts.reshape(-1, 3)


@pytest.mark.parametrize("model", PROJECTION_MODELS)
def test_boxes_enclose_the_projected_body_and_point_radially(model: ProjectionModel) -> None:
    cam = FisheyeCamera.for_disc(
        608, disc_radius=300.0, fov_deg=190.0, model=model, position=np.array([0.0, 0.0, 3.0])
    )
    places = [(0.5, 0.2), (1.5, -1.0), (-2.5, 1.5), (0.0, -4.0), (3.5, 3.0)]
    points = [_standing_person_points(x, y, i) for i, (x, y) in enumerate(places)]
    boxes = body_boxes(points, cam)
    for pts, box in zip(points, boxes, strict=True):
        uv, _, _ = cam.project(pts)
        assert _inside_box(uv, box, tol=1e-3).all()
        # tight: every side touches the body
        assert not _inside_box(uv, box * np.array([1, 1, 0.97, 0.97, 1]), tol=0).all()
        want = float(radial_angle(torch.tensor(box[0]), torch.tensor(box[1]), 304.0, 304.0))
        assert abs(float(angle_difference(torch.tensor(box[4]), torch.tensor(want)))) < 0.5
    # away from the centre a standing body is long in the radial direction: h is along the body
    far = [b for b, (x, y) in zip(boxes, places, strict=True) if math.hypot(x, y) > 2.0]
    assert all(b[3] > 1.3 * b[2] for b in far)


def test_rendered_frames_boxes_are_radial_and_inside_the_image() -> None:
    renderer = SceneRenderer(SceneConfig(size=320, people=(4, 8)), seed=11)
    total = 0
    for i in range(3):
        frame = renderer.render_frame(i)
        b = torch.tensor(frame.boxes, dtype=torch.float64)
        total += len(b)
        assert frame.image.shape == (320, 320, 3) and frame.image.dtype == np.uint8
        assert len(frame.person_ids) == len(b) == len(set(frame.person_ids.tolist()))
        want = radial_angle(b[:, 0], b[:, 1], 160.0, 160.0)
        assert (angle_difference(b[:, 4], want).abs() < 1.0).all()
        assert ((b[:, :2] > -5) & (b[:, :2] < 325)).all()
        assert (b[:, 2:4] > 1).all()
    assert total >= 6


def test_drawn_people_are_where_their_boxes_are() -> None:
    """Pixels in a box differ from the empty room there: the body was drawn inside its box."""
    cfg = SceneConfig(size=256, people=(3, 3), lighting="normal", jpeg_quality=0, distractors=False)
    renderer = SceneRenderer(cfg, seed=5)
    rng = np.random.default_rng(0)
    scene = renderer.make_scene(rng)
    people = renderer.place_people(rng, scene.room)
    empty = renderer.draw(scene, [], np.random.default_rng(1)).image.astype(np.int16)
    full = renderer.draw(scene, people, np.random.default_rng(1))
    changed = np.abs(full.image.astype(np.int16) - empty).max(axis=2) > 24
    ys, xs = np.nonzero(changed)
    pts = np.stack([xs + 0.5, ys + 0.5], axis=1)
    inside_any = np.zeros(len(pts), bool)
    for box in full.boxes:
        inside_any |= _inside_box(pts, box, tol=3.0)
    assert len(full.boxes) >= 1
    # nearly every changed pixel belongs to some person's box (blur and shadows spill a little)
    assert inside_any.mean() > 0.8
