"""Articulated people: appearance, poses and their capsule parts (metres, world frame, Z up).

A person is 15-19 tapered capsules (head with hair, neck, torso, pelvis, arms, hands, legs, feet, and
optionally a long-hair tail, a skirt and a bag) placed by a small forward-kinematics skeleton whose
joint angles make the poses rooms show: standing, walking, sitting, bending, reaching, lying.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from models.synth.mesh import CapsuleQuads, CapsuleTemplate, QuadSoup

# BGR colours in [0, 1]
SKIN_TONES = np.array(
    [[0.80, 0.86, 0.98], [0.68, 0.78, 0.93], [0.55, 0.67, 0.85], [0.42, 0.55, 0.76], [0.30, 0.42, 0.62],
     [0.20, 0.30, 0.47], [0.14, 0.21, 0.34]]
)  # fmt: skip
HAIR_COLOURS = np.array(
    [[0.06, 0.06, 0.07], [0.08, 0.10, 0.14], [0.10, 0.16, 0.25], [0.16, 0.26, 0.40], [0.35, 0.55, 0.72],
     [0.55, 0.58, 0.60], [0.12, 0.22, 0.45], [0.80, 0.80, 0.80]]
)  # fmt: skip
HAIR_WEIGHTS = np.array([0.3, 0.25, 0.18, 0.1, 0.06, 0.06, 0.03, 0.02])
CLOTH_COLOURS = np.array(
    [[0.10, 0.10, 0.10], [0.92, 0.92, 0.92], [0.45, 0.45, 0.45], [0.35, 0.18, 0.10], [0.60, 0.35, 0.20],
     [0.15, 0.15, 0.65], [0.20, 0.45, 0.15], [0.55, 0.75, 0.85], [0.10, 0.55, 0.85], [0.50, 0.20, 0.55],
     [0.70, 0.55, 0.30], [0.25, 0.20, 0.20], [0.20, 0.30, 0.30], [0.75, 0.85, 0.95], [0.30, 0.15, 0.40],
     [0.15, 0.35, 0.60], [0.85, 0.60, 0.65], [0.05, 0.20, 0.10]]
)  # fmt: skip
TROUSER_COLOURS = np.array(
    [[0.45, 0.30, 0.18], [0.30, 0.20, 0.12], [0.08, 0.08, 0.09], [0.25, 0.25, 0.27], [0.45, 0.60, 0.68],
     [0.55, 0.55, 0.55], [0.20, 0.28, 0.32], [0.60, 0.40, 0.25]]
)  # fmt: skip
SHOE_COLOURS = np.array([[0.05, 0.05, 0.05], [0.12, 0.12, 0.14], [0.85, 0.85, 0.85], [0.15, 0.22, 0.32]])

POSES = ("standing", "walking", "sitting", "bending", "reaching", "lying")

# Tessellations (around, cap rings, body rings) per part kind and level of detail (0 = finest); a
# person's level follows how many pixels a metre covers where they stand.
_LEVELS = {
    "head": [(12, 4, 1), (10, 3, 1), (8, 2, 1)],
    "torso": [(14, 3, 3), (10, 2, 2), (8, 2, 1)],
    "limb": [(8, 2, 2), (7, 2, 1), (6, 1, 1)],
    "small": [(6, 2, 1), (5, 1, 1), (4, 1, 1)],
}
TEMPLATES = {
    f"{kind}/{lod}": CapsuleTemplate(*t) for kind, levels in _LEVELS.items() for lod, t in enumerate(levels)
}
LOD_PX_PER_M = (90.0, 45.0)  # finest level above the first, middle level above the second


def level_of_detail(px_per_m: float) -> int:
    """Tessellation level (0 finest .. 2 coarsest) for a body covering ``px_per_m`` pixels per metre."""
    return 0 if px_per_m >= LOD_PX_PER_M[0] else 1 if px_per_m >= LOD_PX_PER_M[1] else 2


# pattern codes used by the colouring
SOLID, HSTRIPES, VSTRIPES, CHECKS, SPLIT, HAIR, JACKET = 0, 1, 2, 3, 4, 5, 6


@dataclass
class Appearance:
    """How a person looks: sizes in metres, colours BGR in [0, 1]."""

    height: float
    build: float
    skin: np.ndarray
    hair: np.ndarray
    hair_style: str  # "short" | "long" | "bald"
    top: np.ndarray
    top2: np.ndarray
    top_pattern: int
    stripes: float
    long_sleeves: bool
    bottom: np.ndarray
    bottom_kind: str  # "trousers" | "shorts" | "skirt"
    shoes: np.ndarray
    bag: str  # "none" | "backpack" | "shoulder"
    bag_colour: np.ndarray
    hat: np.ndarray | None = None  # a cap's colour


def _jitter(rng: np.random.Generator, colour: np.ndarray, amount: float = 0.08) -> np.ndarray:
    return np.clip(colour * rng.uniform(1 - amount, 1 + amount, 3) * rng.uniform(0.85, 1.15), 0.02, 1.0)


def sample_appearance(rng: np.random.Generator) -> Appearance:
    """A random person's sizes, skin, hair and clothes."""
    child = rng.random() < 0.04
    height = float(rng.uniform(1.05, 1.4) if child else np.clip(rng.normal(1.71, 0.09), 1.48, 1.98))
    build = float(rng.uniform(0.85, 1.3))
    hair_style = str(rng.choice(["short", "long", "bald"], p=[0.6, 0.33, 0.07]))
    top = _jitter(rng, CLOTH_COLOURS[rng.integers(len(CLOTH_COLOURS))])
    top2 = _jitter(rng, CLOTH_COLOURS[rng.integers(len(CLOTH_COLOURS))])
    pattern = int(rng.choice([SOLID, HSTRIPES, VSTRIPES, CHECKS, JACKET], p=[0.5, 0.13, 0.06, 0.11, 0.2]))
    kind = str(rng.choice(["trousers", "shorts", "skirt"], p=[0.8, 0.07, 0.13]))
    bottom_palette = CLOTH_COLOURS if kind == "skirt" else TROUSER_COLOURS
    return Appearance(
        height=height,
        build=build,
        skin=_jitter(rng, SKIN_TONES[rng.integers(len(SKIN_TONES))], 0.04),
        hair=_jitter(rng, HAIR_COLOURS[rng.choice(len(HAIR_COLOURS), p=HAIR_WEIGHTS)], 0.05),
        hair_style=hair_style,
        top=top,
        top2=top2,
        top_pattern=pattern,
        stripes=float(rng.uniform(4, 14)),
        long_sleeves=bool(pattern == JACKET or rng.random() < 0.55),
        bottom=_jitter(rng, bottom_palette[rng.integers(len(bottom_palette))]),
        bottom_kind=kind,
        shoes=_jitter(rng, SHOE_COLOURS[rng.integers(len(SHOE_COLOURS))], 0.05),
        bag=str(rng.choice(["none", "backpack", "shoulder"], p=[0.75, 0.15, 0.10])),
        bag_colour=_jitter(rng, CLOTH_COLOURS[rng.integers(len(CLOTH_COLOURS))]),
        hat=_jitter(rng, CLOTH_COLOURS[rng.integers(len(CLOTH_COLOURS))]) if rng.random() < 0.06 else None,
    )


@dataclass
class Pose:
    """Joint angles in radians (flexion forward is positive) and the body's resting height (m).

    ``lying`` turns the whole body onto its back; ``base_z`` is the height of the body's lowest point
    (0 on the floor, a seat height when lying on a sofa).
    """

    torso_pitch: float = 0.0
    head_pitch: float = 0.0
    hip_l: float = 0.0
    hip_r: float = 0.0
    knee_l: float = 0.0
    knee_r: float = 0.0
    shoulder_l: float = 0.0
    shoulder_r: float = 0.0
    abduct_l: float = 0.12
    abduct_r: float = 0.12
    elbow_l: float = 0.2
    elbow_r: float = 0.2
    lying: float = 0.0
    base_z: float = 0.0

    def lerp(self, other: Pose, t: float) -> Pose:
        """The pose ``t`` of the way (0..1) from this one to ``other``."""
        return replace(
            self,
            **{f.name: (1 - t) * getattr(self, f.name) + t * getattr(other, f.name) for f in fields(self)},
        )


@dataclass
class Person:
    """A person in the scene: id, looks, pose and place (m, yaw radians from +X).

    Made by ``scene.SceneRenderer`` (still frames) and ``sequence.Simulation`` (clips); lives here, with
    the looks and poses it is made of, so neither of those modules imports the other for it.
    """

    pid: int
    app: Appearance
    pose: Pose
    x: float
    y: float
    yaw: float


def make_pose(kind: str, rng: np.random.Generator, phase: float | None = None) -> Pose:
    """A pose of the given kind (one of ``POSES``) with random variation; ``phase`` (radians) is the
    gait phase for walking."""
    u = rng.uniform
    if kind == "standing":
        r = rng.random()
        p = Pose(torso_pitch=u(-0.05, 0.12), head_pitch=u(-0.1, 0.4), knee_l=u(0, 0.1), knee_r=u(0, 0.1))
        p.shoulder_l, p.shoulder_r = u(-0.15, 0.3), u(-0.15, 0.3)
        p.elbow_l, p.elbow_r = u(0.1, 0.5), u(0.1, 0.5)
        if r < 0.3:  # phone or cup in hand
            p.shoulder_r, p.elbow_r = u(0.3, 0.7), u(1.3, 1.9)
        elif r < 0.45:  # arms crossed / hands in front
            p.shoulder_l = p.shoulder_r = u(0.3, 0.6)
            p.elbow_l = p.elbow_r = u(1.6, 2.1)
            p.abduct_l = p.abduct_r = -0.05
        return p
    if kind == "walking":
        ph = u(0, 2 * math.pi) if phase is None else phase
        amp = u(0.3, 0.45)
        s = math.sin(ph)
        p = Pose(torso_pitch=u(0.0, 0.12), head_pitch=u(0.0, 0.3))
        p.hip_l, p.hip_r = amp * s, -amp * s
        p.knee_l = max(0.0, 0.9 * math.sin(ph + 1.2)) * 0.8 + 0.05
        p.knee_r = max(0.0, 0.9 * math.sin(ph + 1.2 + math.pi)) * 0.8 + 0.05
        p.shoulder_l, p.shoulder_r = -0.6 * amp * s, 0.6 * amp * s
        p.elbow_l = p.elbow_r = u(0.2, 0.6)
        return p
    if kind == "sitting":
        p = Pose(torso_pitch=u(-0.15, 0.35), head_pitch=u(0.0, 0.5))
        p.hip_l, p.hip_r = u(1.35, 1.65), u(1.35, 1.65)
        p.knee_l, p.knee_r = p.hip_l + u(-0.4, 0.3), p.hip_r + u(-0.4, 0.3)
        p.shoulder_l, p.shoulder_r = u(0.3, 1.1), u(0.3, 1.1)
        p.elbow_l, p.elbow_r = u(0.6, 1.6), u(0.6, 1.6)
        return p
    if kind == "bending":
        pitch = u(0.7, 1.4)
        return Pose(
            torso_pitch=pitch, head_pitch=u(-0.3, 0.2), knee_l=u(0, 0.3), knee_r=u(0, 0.3),
            shoulder_l=pitch + u(-0.2, 0.4), shoulder_r=pitch + u(-0.2, 0.4), elbow_l=u(0, 0.4), elbow_r=u(0, 0.4),
        )  # fmt: skip
    if kind == "reaching":
        p = Pose(torso_pitch=u(-0.1, 0.3), head_pitch=u(-0.4, 0.1))
        p.shoulder_r, p.elbow_r, p.abduct_r = u(1.2, 2.8), u(0.0, 0.4), u(0.0, 0.4)
        p.shoulder_l = u(-0.1, 0.8)
        return p
    if kind == "lying":
        p = Pose(head_pitch=u(-0.2, 0.2), hip_l=u(0, 0.3), hip_r=u(0, 0.3), lying=1.0)
        p.knee_l, p.knee_r = p.hip_l * u(0.5, 1.5), p.hip_r * u(0.5, 1.5)
        p.shoulder_l, p.shoulder_r = u(-0.2, 0.4), u(-0.2, 0.4)
        p.abduct_l, p.abduct_r = u(0.1, 0.6), u(0.1, 0.6)
        return p
    raise ValueError(f"unknown pose {kind!r}; expected one of {POSES}")


@dataclass
class CapsuleSpecs:
    """Parts of many people for one capsule template, as arrays ``[K, ...]`` (see ``mesh.capsules``)."""

    a: list[np.ndarray]
    b: list[np.ndarray]
    ra: list[float]
    rb: list[float]
    ref: list[np.ndarray]
    scale_u: list[float]
    cap: list[float]
    c1: list[np.ndarray]
    c2: list[np.ndarray]
    pattern: list[int]
    param: list[float]
    owner: list[int]

    @staticmethod
    def new() -> CapsuleSpecs:
        return CapsuleSpecs([], [], [], [], [], [], [], [], [], [], [], [])

    def add(self, a, b, ra, rb, ref, c1, *, scale_u=1.0, cap=1.0, c2=None, pattern=SOLID, param=0.0, owner=0):
        self.a.append(np.asarray(a, float))
        self.b.append(np.asarray(b, float))
        self.ra.append(float(ra))
        self.rb.append(float(rb))
        self.ref.append(np.asarray(ref, float))
        self.scale_u.append(float(scale_u))
        self.cap.append(float(cap))
        self.c1.append(np.asarray(c1, float))
        self.c2.append(np.asarray(c1 if c2 is None else c2, float))
        self.pattern.append(int(pattern))
        self.param.append(float(param))
        self.owner.append(int(owner))

    def __len__(self) -> int:
        return len(self.a)


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def add_person(
    specs: dict[str, CapsuleSpecs],
    app: Appearance,
    pose: Pose,
    x: float,
    y: float,
    yaw: float,
    owner: int,
    lod: int = 0,
) -> None:
    """Append a posed person's capsules to ``specs`` (one ``CapsuleSpecs`` per template name).

    Body-local frame: x forward, y to the person's left, z up, pelvis at the origin. ``yaw`` turns the
    forward direction (radians from world +X, counter-clockwise seen from above).
    """
    H, bw = app.height, app.build
    parts: list[tuple[str, dict]] = []

    def part(template: str, a, b, ra, rb, ref, c1, **kw) -> None:
        parts.append(
            (
                template,
                dict(a=np.asarray(a, float), b=np.asarray(b, float), ra=ra, rb=rb, ref=ref, c1=c1, **kw),
            )
        )

    up = np.array([0.0, 0.0, 1.0])
    fwd = np.array([1.0, 0.0, 0.0])
    left = np.array([0.0, 1.0, 0.0])
    pitch = pose.torso_pitch
    t_up = np.array([math.sin(pitch), 0.0, math.cos(pitch)])
    t_fwd = np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
    pelvis = np.zeros(3)
    neck = pelvis + t_up * 0.30 * H
    # pelvis (bottom clothes) and torso (top)
    r_hip = 0.088 * H * bw
    part(
        "limb",
        pelvis - t_up * 0.04 * H,
        pelvis + t_up * 0.06 * H,
        r_hip,
        r_hip * 1.02,
        t_fwd,
        app.bottom,
        scale_u=0.62,
        cap=0.5,
    )
    r_chest = 0.098 * H * bw
    part("torso", pelvis + t_up * 0.05 * H, neck - t_up * 0.03 * H, r_hip * 0.98, r_chest, t_fwd, app.top,
         c2=app.top2, pattern=app.top_pattern, param=app.stripes, scale_u=0.58, cap=0.45)  # fmt: skip
    # neck and head (with hair)
    h_pitch = pitch + pose.head_pitch
    h_up = np.array([math.sin(h_pitch), 0.0, math.cos(h_pitch)])
    h_fwd = np.array([math.cos(h_pitch), 0.0, -math.sin(h_pitch)])
    neck_top = neck + t_up * 0.045 * H
    part("small", neck - t_up * 0.02 * H, neck_top, 0.026 * H, 0.024 * H, t_fwd, app.skin)
    r_head = 0.047 * H
    chin = neck_top - h_fwd * 0.01 * H
    # hair code: top line (fraction of the head's height) + 10 for long hair + 100 for a cap only
    hair_param = {"short": 0.62, "long": 0.55, "bald": 1.5}[app.hair_style] + (
        10.0 if app.hair_style == "long" else 0.0
    )
    if app.hat is not None:
        hair_param = 100.58
    part("head", chin + h_up * r_head, chin + h_up * (0.13 * H - r_head) - h_fwd * 0.004 * H, r_head,
         r_head * (1.06 if app.hair_style != "bald" else 1.0), h_fwd, app.skin,
         c2=app.hair if app.hat is None else app.hat, pattern=HAIR, param=hair_param, scale_u=1.2)  # fmt: skip
    if app.hair_style == "long" and app.hat is None:
        back = chin + h_up * 0.07 * H - h_fwd * 0.04 * H
        part(
            "small",
            back,
            back - t_up * 0.12 * H - t_fwd * 0.02 * H,
            0.045 * H,
            0.03 * H,
            t_fwd,
            app.hair,
            scale_u=0.6,
        )
    # arms
    for side, flex, abd, elbow in (
        (1.0, pose.shoulder_l, pose.abduct_l, pose.elbow_l),
        (-1.0, pose.shoulder_r, pose.abduct_r, pose.elbow_r),
    ):
        shoulder = neck - t_up * 0.035 * H + left * side * (r_chest * 0.92 + 0.012 * H)
        d = _unit(-t_up * math.cos(flex) + t_fwd * math.sin(flex))
        d = _unit(d * math.cos(abd) + left * side * math.sin(abd))
        elbow_p = shoulder + d * 0.17 * H
        perp = t_fwd + t_up * 0.3 - d * float(np.dot(t_fwd + t_up * 0.3, d))
        perp = _unit(perp) if np.linalg.norm(perp) > 1e-3 else t_up
        fdir = _unit(d * math.cos(elbow) + perp * math.sin(elbow))
        wrist = elbow_p + fdir * 0.15 * H
        r_arm = 0.028 * H * math.sqrt(bw)
        sleeve = app.top
        part("limb", shoulder, elbow_p, r_arm, r_arm * 0.85, fdir, sleeve, c2=app.skin,
             pattern=SPLIT if not app.long_sleeves else SOLID, param=0.6)  # fmt: skip
        part("limb", elbow_p, wrist, r_arm * 0.85, r_arm * 0.68, fdir, sleeve if app.long_sleeves else app.skin,
             c2=app.skin, pattern=SPLIT if app.long_sleeves else SOLID, param=0.88)  # fmt: skip
        part("small", wrist, wrist + fdir * 0.055 * H, 0.019 * H, 0.016 * H, left, app.skin, scale_u=0.55)
        if side < 0 and app.bag == "shoulder":
            bag_c = pelvis + left * side * (r_hip + 0.04 * H) + t_up * 0.02 * H
            part("small", bag_c - up * 0.05 * H, bag_c + up * 0.05 * H, 0.06 * H, 0.06 * H, fwd, app.bag_colour,
                 scale_u=0.35, cap=0.4)  # fmt: skip
    # legs
    skirt = app.bottom_kind == "skirt"
    for side, hip, knee in ((1.0, pose.hip_l, pose.knee_l), (-1.0, pose.hip_r, pose.knee_r)):
        hip_p = pelvis + left * side * 0.048 * H * bw
        tdir = np.array([math.sin(hip), 0.0, -math.cos(hip)])
        knee_p = hip_p + tdir * 0.245 * H
        sdir = np.array([math.sin(hip - knee), 0.0, -math.cos(hip - knee)])
        ankle = knee_p + sdir * 0.24 * H
        r_thigh = 0.052 * H * bw
        thigh_c = app.skin if app.bottom_kind == "shorts" else app.bottom
        part("limb", hip_p, knee_p, r_thigh, r_thigh * 0.68, fwd, app.bottom if not skirt else app.skin, c2=thigh_c,
             pattern=SPLIT if app.bottom_kind == "shorts" else SOLID, param=0.55)  # fmt: skip
        shin_c = app.skin if app.bottom_kind != "trousers" else app.bottom
        part("limb", knee_p, ankle, r_thigh * 0.66, r_thigh * 0.45, fwd, shin_c)
        foot_dir = np.array([math.cos(hip - knee), 0.0, math.sin(hip - knee)])
        heel = ankle - foot_dir * 0.025 * H - np.array([0, 0, 0.022 * H])
        part("small", heel, heel + foot_dir * 0.11 * H, 0.022 * H, 0.024 * H, up, app.shoes, scale_u=0.6)
    if skirt:
        part("torso", pelvis, pelvis + np.array([0.04 * H * math.sin(max(pose.hip_l, pose.hip_r)), 0, 0]) - up * 0.2 * H,
             r_hip * 1.02, r_hip * 1.35, t_fwd, app.bottom, scale_u=0.8, cap=0.2)  # fmt: skip
    if app.bag == "backpack":
        bp = pelvis + t_up * 0.2 * H - t_fwd * (r_chest * 0.58 + 0.045 * H)
        part("small", bp - t_up * 0.07 * H, bp + t_up * 0.07 * H, 0.075 * H * bw, 0.07 * H * bw, t_fwd, app.bag_colour,
             scale_u=0.45, cap=0.5)  # fmt: skip

    # body-local -> world: lying turns up into -x (face up), then yaw, then rest on base_z
    rot = _rot_z(yaw)
    if pose.lying > 0:
        rot = rot @ _rot_y(-math.pi / 2 * pose.lying)
    lows = []
    for _, p in parts:
        for key in ("a", "b", "ref"):
            p[key] = p[key] @ rot.T
        r = max(p["ra"], p["rb"])
        lows.append(min(p["a"][2], p["b"][2]) - r * (0.6 if p["ref"] is not None else 1))
    # feet and pelvis carry most of the weight; approximate the lowest surface point by the end points
    # minus radius (shoes: their flattened radius)
    low = min(lows)
    shift = np.array([x, y, pose.base_z - low])
    for name, p in parts:
        specs[f"{name}/{lod}"].add(
            p.pop("a") + shift,
            p.pop("b") + shift,
            p.pop("ra"),
            p.pop("rb"),
            p.pop("ref"),
            p.pop("c1"),
            owner=owner,
            **p,
        )


def new_specs() -> dict[str, CapsuleSpecs]:
    """One empty ``CapsuleSpecs`` per template."""
    return {name: CapsuleSpecs.new() for name in TEMPLATES}


def _pattern_colours(specs: CapsuleSpecs, q: CapsuleQuads) -> np.ndarray:
    """Albedo ``[K, Q, 3]`` of tessellated capsules from each part's colours and pattern."""
    c1 = np.stack(specs.c1)[:, None, :]
    c2 = np.stack(specs.c2)[:, None, :]
    pattern = np.array(specs.pattern)[:, None]
    param = np.array(specs.param)[:, None]
    s, phi = q.s[None, :], q.phi[None, :]
    hs = (np.floor(s * param) % 2).astype(bool)
    vs = (np.floor(phi / (2 * math.pi) * 7) % 2).astype(bool)
    top_line = np.mod(param, 10.0)
    long_hair = np.mod(param, 100.0) >= 10.0
    sides = (top_line < 1.2) & (param < 100.0)
    hair = (
        (s > top_line)
        | ((np.cos(phi) < -0.2) & (s > np.where(long_hair, 0.08, 0.4)) & sides)
        | ((np.abs(np.sin(phi)) > 0.75) & (s > top_line - 0.12) & sides)
    )
    front = (np.cos(phi) > 0.75) & (s > 0.2)  # the shirt showing between an open jacket's sides
    second = np.select(
        [
            pattern == HSTRIPES,
            pattern == VSTRIPES,
            pattern == CHECKS,
            pattern == SPLIT,
            pattern == HAIR,
            pattern == JACKET,
        ],
        [hs, vs, hs ^ vs, s > param, hair, front],
        default=False,
    )
    return np.where(second[..., None], c2, c1)


def capsule_soup(specs: dict[str, CapsuleSpecs], rng: np.random.Generator) -> QuadSoup:
    """Tessellate and colour every capsule in ``specs`` (people and props) into one soup."""
    from models.synth.mesh import capsules

    parts = []
    for name, sp in specs.items():
        if not len(sp):
            continue
        q = capsules(
            TEMPLATES[name], np.stack(sp.a), np.stack(sp.b), np.array(sp.ra), np.array(sp.rb), np.stack(sp.ref),
            np.array(sp.scale_u), np.array(sp.cap),
        )  # fmt: skip
        k, n = q.verts.shape[:2]
        albedo = _pattern_colours(sp, q) * rng.uniform(0.95, 1.05, (k, n, 1))
        owner = np.repeat(np.array(sp.owner, np.int32)[:, None], n, axis=1)
        parts.append(QuadSoup(q.verts.reshape(-1, 4, 3), q.normals.reshape(-1, 3), albedo.reshape(-1, 3).astype(np.float32),
                              owner.reshape(-1), np.zeros(k * n, np.float32)))  # fmt: skip
    return QuadSoup.concat(parts)
