"""``SceneRenderer``: random indoor scenes seen by a ceiling fisheye camera, with CEPDOF ground truth."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.synth import body as bd
from models.synth.body import Person
from models.synth.camera import PROJECTION_MODELS, FisheyeCamera, rotation_matrix
from models.synth.lighting import (
    LIGHTINGS,
    MIXED_WEIGHTS,
    Lighting,
    Lights,
    Look,
    disc_mask,
    sample_lights,
    sample_look,
    vignette,
)
from models.synth.mesh import QuadSoup
from models.synth.raster import body_boxes, draw_blob_shadows, draw_quads
from models.synth.room import (
    STYLES,
    Room,
    RoomView,
    add_clothes_on_chairs,
    furniture_soup,
    render_room,
    sample_room,
)
from models.synth.sequence import Simulation


@dataclass
class SceneConfig:
    """What to render. ``people`` is an inclusive range per scene; ``jpeg_quality`` None = random;
    ``rooms`` the room styles to draw from, equally often (empty: all of ``STYLES``, weighted)."""

    size: int = 608
    lighting: str = "mixed"
    people: tuple[int, int] = (1, 15)
    distractors: bool = True
    jpeg_quality: int | None = None
    min_visible: float = 0.08  # drop a person's box when fewer of its box's pixels show the person
    hall_crowd: float = 2.5  # big halls get this many times the people range (crowds like exhibitions)
    rooms: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.size < 64 or self.size > 4096:
            raise ValueError(f"size must be 64..4096 pixels, got {self.size}")
        if self.lighting not in LIGHTINGS:
            raise ValueError(f"lighting must be one of {', '.join(LIGHTINGS)}, got {self.lighting!r}")
        lo, hi = self.people
        if lo < 0 or hi < lo or hi > 200:
            raise ValueError(f"people must be a range MIN-MAX with 0 <= MIN <= MAX <= 200, got {lo}-{hi}")
        if not 0 <= self.hall_crowd <= 20:
            raise ValueError(f"hall_crowd must be 0..20, got {self.hall_crowd}")
        unknown = [r for r in self.rooms if r not in STYLES]
        if unknown:
            raise ValueError(f"rooms must be among {', '.join(STYLES)}, got {', '.join(unknown)}")
        if self.jpeg_quality is not None and not 0 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg quality must be 0..100 (0 = no JPEG artefacts), got {self.jpeg_quality}")


@dataclass
class Frame:
    """A rendered frame: ``image [H, W, 3]`` uint8 BGR, ``boxes [N, 5]`` float32, ``person_ids [N]``;
    ``visibility [N]`` float32 is the share of each box's pixels that show its person (occluders,
    furniture and the box's own background take the rest, so it is under 1 even unoccluded)."""

    image: np.ndarray
    boxes: np.ndarray
    person_ids: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)
    visibility: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))


@dataclass
class Scene:
    """Everything fixed while people move: camera, room, light, sensor look and cached renders."""

    cam: FisheyeCamera
    room: Room
    lights: Lights
    look: Look
    view: RoomView
    static: QuadSoup
    mask: np.ndarray
    vig: np.ndarray
    info: dict[str, Any]


def pick_lighting(rng: np.random.Generator, lighting: str) -> Lighting:
    if lighting != "mixed":
        return lighting  # type: ignore[return-value]
    names = list(MIXED_WEIGHTS)
    return names[int(rng.choice(len(names), p=np.array(list(MIXED_WEIGHTS.values()))))]  # type: ignore[return-value]


class SceneRenderer:
    """Renders random overhead-fisheye scenes; the k-th ``render()`` of a seed is always the same.

    ``SceneRenderer(608, seed=0)`` or ``SceneRenderer(SceneConfig(...), seed=0)``.
    """

    def __init__(self, config: SceneConfig | int = 608, seed: int = 0) -> None:
        self.config = SceneConfig(size=config) if isinstance(config, int) else config
        self.seed = int(seed)
        self._index = 0

    # -- public API -------------------------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The next random scene: ``(image_bgr [H, W, 3] uint8, boxes [N, 5] float32, person_ids [N])``."""
        frame = self.render_frame(self._index)
        self._index += 1
        return frame.image, frame.boxes, frame.person_ids

    def render_frame(self, index: int) -> Frame:
        """Scene number ``index`` of this seed (independent of call order)."""
        rng = np.random.default_rng([self.seed, index])
        scene = self.make_scene(rng)
        people = self.place_people(rng, scene.room, near=scene.cam.position)
        return self.draw(scene, people, rng)

    def sequence(self, frames: int, fps: float = 10.0, index: int = 0) -> Iterator[Frame]:
        """A clip of ``frames`` frames at ``fps`` in one room: people come in, walk, sit down, leave.

        Each frame's ``info`` also has ``lines`` (the doors' counting lines in the image,
        ``models.synth.doors.image_line``) and ``crossings`` (``{"line", "person_id", "direction"}``
        of the people who crossed one since the previous frame).
        """
        from models.synth.doors import CrossingRecorder, door_lines, image_line

        rng = np.random.default_rng([self.seed, index, 7])
        scene = self.make_scene(rng)
        sim = Simulation(rng, scene.room, self.config.people, fps)
        lines = door_lines(scene.room)
        recorder = CrossingRecorder(lines)
        drawn = [image_line(scene.cam, line) for line in lines]
        for _ in range(frames):
            people = sim.step()
            crossings = recorder.step({p.pid: (p.x, p.y) for p in people})
            frame = self.draw(scene, people, rng)
            frame.info["lines"] = drawn
            frame.info["crossings"] = crossings
            yield frame

    # -- building blocks --------------------------------------------------------------------------
    def make_scene(self, rng: np.random.Generator) -> Scene:
        """A random camera, room, light and sensor look."""
        cfg = self.config
        size = cfg.size
        lighting = pick_lighting(rng, cfg.lighting)
        height = float(rng.uniform(2.5, 4.0))
        fov = float(rng.uniform(180.0, 200.0))
        model = PROJECTION_MODELS[int(rng.integers(len(PROJECTION_MODELS)))]
        disc = size / 2 * float(rng.uniform(0.93, 1.0))
        ppm = float(np.clip(size / 10.0, 40, 110))
        room = sample_room(rng, ppm, height, str(rng.choice(cfg.rooms)) if cfg.rooms else None)
        centre = (room.lo + room.hi) / 2
        span = room.hi - room.lo
        pos = np.array(
            [centre[0] + rng.normal(0, 0.12) * span[0], centre[1] + rng.normal(0, 0.12) * span[1], height]
        )
        pos[:2] = np.clip(pos[:2], room.lo[:2] + 0.8, room.hi[:2] - 0.8)
        tilt = np.clip(rng.normal(0, math.radians(1.5), 2), -math.radians(4), math.radians(4))
        rot = rotation_matrix(float(rng.uniform(0, 2 * math.pi)), float(tilt[0]), float(tilt[1]))
        cam = FisheyeCamera.for_disc(
            size, disc_radius=disc, fov_deg=fov, model=model, position=pos, rotation=rot
        )
        lights = sample_lights(rng, lighting, room.lo, room.hi, pos)
        look = sample_look(rng, lighting, cfg.jpeg_quality)
        if cfg.distractors:
            add_clothes_on_chairs(rng, room, 0.12)
        view = render_room(room, cam, lights)
        static = QuadSoup.concat([furniture_soup(room, rng), bd.capsule_soup({"limb/0": room.props}, rng)])
        info = {
            "lighting": lighting,
            "model": model,
            "fov_deg": round(fov, 2),
            "camera_height_m": round(height, 3),
            "focal_px": round(cam.focal, 3),
            "principal_point": [cam.centre[0], cam.centre[1]],
            "disc_radius_px": round(disc, 2),
            "room_m": [round(float(v), 2) for v in span],
            "style": room.style,
        }
        return Scene(cam, room, lights, look, view, static, disc_mask(size, cam.centre, disc),
                     vignette(size, cam.centre, disc, float(rng.uniform(0.15, 0.5))), info)  # fmt: skip

    def place_people(
        self, rng: np.random.Generator, room: Room, near: np.ndarray | None = None
    ) -> list[Person]:
        """Random people in free places, on seats and sofas, alone and in groups; half of those
        standing about are drawn within three camera heights of ``near`` (the camera), so that big
        rooms have people under the camera as well as at the rim."""
        lo, hi = self.config.people
        n = int(rng.integers(lo, hi + 1))
        if room.style == "hall":
            n = min(200, round(n * self.config.hall_crowd))
        people: list[Person] = []
        taken: list[tuple[float, float]] = []

        def free(x: float, y: float, clearance: float = 0.45) -> bool:
            return room.is_free(x - 0.18, y - 0.18, x + 0.18, y + 0.18, margin=0.02) and all(
                math.hypot(x - a, y - b) > clearance for a, b in taken
            )

        group: tuple[float, float, float] | None = None
        for pid in range(1, n + 1):
            app = bd.sample_appearance(rng)
            kind = str(rng.choice(bd.POSES, p=[0.32, 0.28, 0.25, 0.06, 0.06, 0.03]))
            if kind == "sitting":
                seats = [s for s in room.seats if not s.taken]
                if seats:
                    s = seats[int(rng.integers(len(seats)))]
                    s.taken = True
                    back = 0.06
                    x, y = s.x - back * math.cos(s.yaw), s.y - back * math.sin(s.yaw)
                    people.append(
                        Person(pid, app, bd.make_pose("sitting", rng), x, y, s.yaw + rng.normal(0, 0.15))
                    )
                    taken.append((x, y))
                    continue
                kind = "standing"
            if kind == "lying":
                pose = bd.make_pose("lying", rng)
                if room.sofas and rng.random() < 0.6:
                    sx, sy, syaw, seat_h = room.sofas[int(rng.integers(len(room.sofas)))]
                    pose.base_z = seat_h
                    people.append(Person(pid, app, pose, sx, sy, syaw))
                    taken.append((sx, sy))
                    continue
            else:
                pose = bd.make_pose(kind, rng)
            for _ in range(30):
                if group is not None and rng.random() < 0.6:
                    gx, gy, gr = group
                    a = rng.uniform(0, 2 * math.pi)
                    x, y = gx + gr * math.cos(a), gy + gr * math.sin(a)
                    yaw = a + math.pi + rng.normal(0, 0.4)
                elif near is not None and rng.random() < 0.5:
                    a, d = rng.uniform(0, 2 * math.pi), 3 * near[2] * math.sqrt(rng.random())
                    x, y = near[0] + d * math.cos(a), near[1] + d * math.sin(a)
                    yaw = rng.uniform(0, 2 * math.pi)
                else:
                    x = rng.uniform(room.lo[0] + 0.3, room.hi[0] - 0.3)
                    y = rng.uniform(room.lo[1] + 0.3, room.hi[1] - 0.3)
                    yaw = rng.uniform(0, 2 * math.pi)
                if free(x, y, 1.2 if kind == "lying" else 0.45):
                    if rng.random() < 0.3:
                        group = (x, y, float(rng.uniform(0.55, 0.9)))
                    people.append(Person(pid, app, pose, x, y, yaw))
                    taken.append((x, y))
                    break
        return people

    def draw(self, scene: Scene, people: list[Person], rng: np.random.Generator) -> Frame:
        """Render ``people`` into ``scene`` and compute their boxes."""
        cam = scene.cam
        img = scene.view.radiance.copy()
        specs = bd.new_specs()
        for k, p in enumerate(people, start=1):
            dist = float(np.linalg.norm(np.array([p.x, p.y, 1.0]) - cam.position))
            bd.add_person(
                specs, p.app, p.pose, p.x, p.y, p.yaw, owner=k, lod=bd.level_of_detail(cam.focal / dist)
            )
        psoup = bd.capsule_soup(specs, rng)
        draw_blob_shadows(
            img, cam, [(p.x, p.y, 0.28 * p.app.build) for p in people if p.pose.base_z == 0], 0.35
        )
        if scene.room.glossy > 0 and len(psoup):
            refl = img.copy()
            draw_quads(refl, QuadSoup.concat([scene.static, psoup]).mirrored_z(), cam, scene.lights)
            g = scene.room.glossy
            floor = scene.view.floor
            img[floor] = img[floor] * (1 - g) + refl[floor] * g
        canvas = np.concatenate([img, np.zeros((*img.shape[:2], 1), np.float32)], axis=2)
        draw_quads(canvas, QuadSoup.concat([scene.static, psoup]), cam, scene.lights, with_ids=True)
        ids = canvas[..., 3].astype(np.int32)
        shading = _fabric_and_contours(ids, rng)
        image = scene_look_develop(canvas[..., :3], scene, rng, shading)
        if not people:
            return Frame(image, np.zeros((0, 5), np.float32), np.zeros(0, np.int64), dict(scene.info))
        points = [psoup.verts[psoup.owner == k].reshape(-1, 3) for k in range(1, len(people) + 1)]
        boxes = body_boxes(points, cam)
        visible = np.bincount(ids.ravel(), minlength=len(people) + 1)[1:]
        area = boxes[:, 2] * boxes[:, 3]
        min_px = max(6.0, 20.0 * (self.config.size / 608) ** 2)
        keep = (visible >= np.maximum(self.config.min_visible * area, min_px)) & (boxes[:, 3] >= 4)
        pids = np.array([p.pid for p in people], np.int64)
        visibility = (visible[keep] / np.maximum(area[keep], 1e-9)).astype(np.float32)
        return Frame(image, boxes[keep], pids[keep], dict(scene.info), visibility)


def scene_look_develop(
    img: np.ndarray, scene: Scene, rng: np.random.Generator, shading: np.ndarray | None = None
) -> np.ndarray:
    """The sensor's image of radiance ``img [H, W, 3]``; ``shading [H, W]`` multiplies it first."""
    from models.synth.lighting import develop

    vig = scene.vig if shading is None else scene.vig * shading[..., None]
    return develop(img, scene.look, rng, scene.mask, vig)


def _fabric_and_contours(ids: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
    """Fabric-like shading noise on people's pixels and soft dark contours where bodies end (a cheap
    stand-in for cloth folds and ambient occlusion), as a multiplier ``[H, W]`` float32 (None: 1)."""
    import cv2

    from models.synth.textures import grain, noise

    person = ids > 0
    if not person.any():
        return None
    h, w = ids.shape
    folds = 0.12 * noise(rng, h, w, max(4.0, w / 90), 2) + 0.05 * grain(rng, h, w)
    edge: np.ndarray = np.zeros((h, w), np.float32)
    edge[1:] += ids[1:] != ids[:-1]
    edge[:, 1:] += ids[:, 1:] != ids[:, :-1]
    edge = cv2.GaussianBlur(np.minimum(edge, 1), (0, 0), max(0.8, w / 600))
    return (1 + folds * person) * (1 - 0.35 * np.minimum(edge * 1.5, 1))
