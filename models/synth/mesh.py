"""Tessellated 3D primitives as a soup of quads (metres, world frame, Z up).

Every primitive is batched: ``K`` capsules (or boxes) of one template come out as one array, so a
whole scene is a handful of numpy calls. A quad is 4 corners ``[4, 3]``; degenerate quads (two equal
corners, at capsule poles) are triangles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class QuadSoup:
    """Quads with their shading inputs.

    Attributes:
        verts: ``[Q, 4, 3]`` corners, metres.
        normals: ``[Q, 3]`` outward unit normals.
        albedo: ``[Q, 3]`` BGR reflectance in ``[0, 1]``.
        owner: ``[Q]`` int32, 0 for the scene, ``k >= 1`` for the k-th person of the frame.
        emission: ``[Q]`` float32, light the quad gives off itself (screens, lamps), in ``[0, 1]``.
    """

    verts: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray
    owner: np.ndarray
    emission: np.ndarray

    @staticmethod
    def empty() -> QuadSoup:
        return QuadSoup(
            np.zeros((0, 4, 3)),
            np.zeros((0, 3)),
            np.zeros((0, 3), np.float32),
            np.zeros(0, np.int32),
            np.zeros(0, np.float32),
        )

    def __len__(self) -> int:
        return len(self.verts)

    @staticmethod
    def concat(parts: list[QuadSoup]) -> QuadSoup:
        parts = [p for p in parts if len(p)]
        if not parts:
            return QuadSoup.empty()
        return QuadSoup(
            np.concatenate([p.verts for p in parts]),
            np.concatenate([p.normals for p in parts]),
            np.concatenate([p.albedo for p in parts]),
            np.concatenate([p.owner for p in parts]),
            np.concatenate([p.emission for p in parts]),
        )

    def mirrored_z(self) -> QuadSoup:
        """The soup reflected in the floor plane ``Z = 0`` (for floor reflections)."""
        flip = np.array([1.0, 1.0, -1.0])
        return QuadSoup(self.verts * flip, self.normals * flip, self.albedo, self.owner, self.emission)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


@dataclass(frozen=True)
class CapsuleTemplate:
    """Tessellation of a capsule: ``around`` segments, ``cap`` rings per end dome, ``along`` body rings."""

    around: int
    cap: int
    along: int

    @property
    def quads(self) -> int:
        return self.around * (2 * self.cap + self.along)


@dataclass
class CapsuleQuads:
    """Output of ``capsules``: ``verts [K, Q, 4, 3]``, ``normals [K, Q, 3]``, and per quad its
    fraction along the capsule ``s [Q]`` (0 at ``a``'s pole, 1 at ``b``'s) and angle about the axis
    ``phi [Q]`` (radians, 0 towards the reference direction ``u``)."""

    verts: np.ndarray
    normals: np.ndarray
    s: np.ndarray
    phi: np.ndarray


def _capsule_rings(t: CapsuleTemplate) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ring layout: which end (0 = a, 1 = b) each ring hangs off, its dome sine and its radius factor.

    Returns ``end [R]`` in [0, 1] (interpolation between ends along the body), ``dome [R]`` in [-1, 1]
    (axial offset in units of the cap length) and ``rho [R]`` in [0, 1] (radius factor).
    """
    ends, domes, rhos = [], [], []
    for k in range(t.cap + 1):
        lat = -math.pi / 2 + k * (math.pi / 2) / t.cap
        ends.append(0.0)
        domes.append(math.sin(lat))
        rhos.append(math.cos(lat))
    for k in range(1, t.along):
        ends.append(k / t.along)
        domes.append(0.0)
        rhos.append(1.0)
    for k in range(t.cap + 1):
        lat = k * (math.pi / 2) / t.cap
        ends.append(1.0)
        domes.append(math.sin(lat))
        rhos.append(math.cos(lat))
    return np.array(ends), np.array(domes), np.array(rhos)


def capsules(
    template: CapsuleTemplate,
    a: np.ndarray,
    b: np.ndarray,
    radius_a: np.ndarray,
    radius_b: np.ndarray,
    ref: np.ndarray,
    scale_u: np.ndarray,
    cap_length: np.ndarray,
) -> CapsuleQuads:
    """Tessellate ``K`` tapered capsules with elliptic cross-sections.

    Args:
        template: the tessellation.
        a, b: ``[K, 3]`` end points of the axes (m).
        radius_a, radius_b: ``[K]`` radii at each end (m), along the direction ``v``.
        ref: ``[K, 3]`` a direction that fixes the cross-section's ``u`` axis (made orthogonal to the
            capsule axis); radii along ``u`` are multiplied by ``scale_u [K]``.
        cap_length: ``[K]`` axial length of each end dome as a fraction of its radius (1 = hemisphere).
    """
    ends, domes, rhos = _capsule_rings(template)
    n_rings = len(ends)
    axis = b - a
    length = np.linalg.norm(axis, axis=-1)
    e = axis / np.maximum(length, 1e-9)[:, None]
    small = length < 1e-9
    if np.any(small):
        e[small] = np.array([0.0, 0.0, 1.0])
    u = ref - (ref * e).sum(-1, keepdims=True) * e
    bad = np.linalg.norm(u, axis=-1) < 1e-6
    if np.any(bad):
        alt = np.where(np.abs(e[bad, 0:1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
        u[bad] = alt - (alt * e[bad]).sum(-1, keepdims=True) * e[bad]
    u = _unit(u)
    v = np.cross(e, u)
    phis = np.linspace(0.0, 2 * math.pi, template.around, endpoint=False)
    cos_p, sin_p = np.cos(phis), np.sin(phis)
    # radius per ring [K, R]
    radius = radius_a[:, None] * (1 - ends[None]) + radius_b[:, None] * ends[None]
    axial = length[:, None] * ends[None] + domes[None] * radius * cap_length[:, None]
    ring_r = radius * rhos[None]
    # points [K, R, A, 3]
    centre = a[:, None, :] + axial[..., None] * e[:, None, :]
    off_u = (ring_r[..., None] * cos_p[None, None]) * scale_u[:, None, None]
    off_v = ring_r[..., None] * sin_p[None, None]
    pts = (
        centre[:, :, None, :]
        + off_u[..., None] * u[:, None, None, :]
        + off_v[..., None] * v[:, None, None, :]
    )
    nxt = np.roll(np.arange(template.around), -1)
    q00 = pts[:, :-1, :, :]
    q01 = pts[:, :-1, nxt, :]
    q11 = pts[:, 1:, nxt, :]
    q10 = pts[:, 1:, :, :]
    verts = np.stack([q00, q01, q11, q10], axis=-2).reshape(len(a), -1, 4, 3)
    # normals from the diagonals, oriented away from the axis
    n = np.cross(verts[:, :, 2] - verts[:, :, 0], verts[:, :, 3] - verts[:, :, 1])
    c = verts.mean(axis=2)
    t_ax = np.clip(((c - a[:, None]) * e[:, None]).sum(-1), 0.0, length[:, None])
    out = c - (a[:, None] + t_ax[..., None] * e[:, None])
    flip = (n * out).sum(-1) < 0
    n[flip] *= -1
    n = _unit(n)
    s_ring = (np.arange(n_rings - 1) + 0.5) / (n_rings - 1)
    s = np.repeat(s_ring, template.around)
    phi = np.tile(phis + math.pi / template.around, n_rings - 1)
    return CapsuleQuads(verts, n, s, phi)


def boxes(
    centre: np.ndarray, axes: np.ndarray, half: np.ndarray, subdiv: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tessellate ``K`` oriented boxes, each face into ``subdiv x subdiv`` quads.

    Args:
        centre: ``[K, 3]`` centres (m).
        axes: ``[K, 3, 3]`` unit axes as columns (box-local x, y, z in world coordinates).
        half: ``[K, 3]`` half extents along those axes (m).
        subdiv: quads per face edge.

    Returns:
        ``verts [K, 6*n*n, 4, 3]``, ``normals [K, 6*n*n, 3]``, ``face [6*n*n]`` (0..5 = +x, -x, +y,
        -y, +z, -z).
    """
    n = subdiv
    g = np.linspace(-1.0, 1.0, n + 1)
    faces_v, faces_n, face_id = [], [], []
    for fi, (k, sign) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]):
        i, j = [d for d in range(3) if d != k]
        # local corner coords [n, n, 4, 3]
        gi0, gj0 = np.meshgrid(g[:-1], g[:-1], indexing="ij")
        gi1, gj1 = np.meshgrid(g[1:], g[1:], indexing="ij")
        corners = np.zeros((n, n, 4, 3))
        corners[..., k] = sign
        corners[..., 0, i], corners[..., 0, j] = gi0, gj0
        corners[..., 1, i], corners[..., 1, j] = gi1, gj0
        corners[..., 2, i], corners[..., 2, j] = gi1, gj1
        corners[..., 3, i], corners[..., 3, j] = gi0, gj1
        faces_v.append(corners.reshape(-1, 4, 3))
        nn = np.zeros((n * n, 3))
        nn[:, k] = sign
        faces_n.append(nn)
        face_id.append(np.full(n * n, fi))
    local = np.concatenate(faces_v)  # [Q, 4, 3]
    local_n = np.concatenate(faces_n)  # [Q, 3]
    scaled = local[None] * half[:, None, None, :]  # [K, Q, 4, 3]
    verts = centre[:, None, None, :] + np.einsum("kqcj,kij->kqci", scaled, axes)
    normals = np.einsum("qj,kij->kqi", local_n, axes)
    return verts, normals, np.concatenate(face_id)


def yaw_axes(yaw: np.ndarray) -> np.ndarray:
    """Box axes ``[K, 3, 3]`` turned by ``yaw [K]`` radians about the vertical."""
    c, s = np.cos(yaw), np.sin(yaw)
    ax = np.zeros((len(yaw), 3, 3))
    ax[:, 0, 0], ax[:, 1, 0] = c, s
    ax[:, 0, 1], ax[:, 1, 1] = -s, c
    ax[:, 2, 2] = 1.0
    return ax
