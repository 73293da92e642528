"""Scene light (ceiling lamps, windows' ambient, an IR illuminator at the camera) and the sensor's
look: exposure, white balance, IR grayscale, low-light noise, motion blur, vignetting, JPEG."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

Lighting = Literal["normal", "dim", "ir", "dark"]
LIGHTINGS: tuple[str, ...] = ("normal", "dim", "ir", "dark", "mixed")
MIXED_WEIGHTS = {"normal": 0.55, "dim": 0.18, "ir": 0.17, "dark": 0.10}


@dataclass
class Lights:
    """Point lamps ``positions [L, 3]`` (m) of ``power [L]``, a BGR ``colour [3]``, an ``ambient``
    level, and ``headlight`` power at ``camera [3]`` (an IR illuminator beside the lens)."""

    positions: np.ndarray
    power: np.ndarray
    colour: np.ndarray
    ambient: float
    headlight: float
    camera: np.ndarray


def shade(points: np.ndarray, normals: np.ndarray, lights: Lights) -> np.ndarray:
    """Diffuse light ``[N, 3]`` (BGR multiplier, ~1 = well lit) at ``points [N, 3]`` with ``normals
    [N, 3]``."""
    level = np.full(len(points), lights.ambient, np.float32)
    for pos, power in zip(lights.positions, lights.power, strict=True):
        d = pos[None, :] - points
        dist = np.linalg.norm(d, axis=1)
        cos = np.einsum("ij,ij->i", normals, d) / np.maximum(dist, 1e-6)
        level += (power * np.clip(cos, 0, None) / (1 + (dist / 2.5) ** 2)).astype(np.float32)
    if lights.headlight > 0:
        d = lights.camera[None, :] - points
        dist = np.linalg.norm(d, axis=1)
        cos = np.einsum("ij,ij->i", normals, d) / np.maximum(dist, 1e-6)
        level += (lights.headlight * np.clip(cos, 0, None) / (1 + (dist / 2.0) ** 2)).astype(np.float32)
    return level[:, None] * lights.colour[None, :].astype(np.float32)


def sample_lights(
    rng: np.random.Generator,
    lighting: Lighting,
    room_min: np.ndarray,
    room_max: np.ndarray,
    camera: np.ndarray,
) -> Lights:
    """Lamps on a grid under the ceiling of the room box ``room_min``..``room_max`` (m)."""
    size = room_max[:2] - room_min[:2]
    spacing = max(float(rng.uniform(2.0, 3.5)), math.sqrt(size[0] * size[1] / 12))  # at most ~12 lamps
    nx, ny = max(1, int(size[0] / spacing)), max(1, int(size[1] / spacing))
    gx = room_min[0] + (np.arange(nx) + 0.5) / nx * size[0]
    gy = room_min[1] + (np.arange(ny) + 0.5) / ny * size[1]
    xx, yy = np.meshgrid(gx, gy)
    pos = np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, room_max[2] - 0.05)], 1)
    pos[:, :2] += rng.normal(0, 0.2, (len(pos), 2))
    power = rng.uniform(0.8, 1.4, len(pos))
    warm = rng.uniform(-0.12, 0.12)
    colour = np.array([1 - warm, 1.0, 1 + warm * 0.8])
    ambient = float(rng.uniform(0.25, 0.55))
    headlight = 0.0
    if lighting == "ir":
        power *= rng.uniform(0.0, 0.3)
        ambient *= 0.3
        headlight = float(rng.uniform(1.5, 3.0))
        colour = np.ones(3)
    elif lighting == "dim":
        if rng.random() < 0.5:  # some lamps off
            power *= rng.random(len(power)) < 0.4
        colour = np.array([0.85, 1.0, 1.15])
    return Lights(pos, power, colour, ambient, headlight, camera.copy())


def vignette(size: int, centre: tuple[float, float], disc_radius: float, strength: float) -> np.ndarray:
    """Lens fall-off ``[H, W, 1]`` float32: 1 at the centre, ``1 - strength`` at the rim."""
    from models.synth.camera import pixel_radius

    r = pixel_radius(size, size, centre[0], centre[1]) * np.float32(1.0 / max(disc_radius, 1.0))
    r2 = np.minimum(r, np.float32(1.2)) ** 2
    return (1 - np.float32(strength) * r2 * np.sqrt(np.sqrt(r2)))[..., None]


def disc_mask(size: int, centre: tuple[float, float], disc_radius: float) -> np.ndarray:
    """Soft-edged image disc ``[H, W, 1]`` float32 (1 inside, 0 outside, ~1.5 px ramp)."""
    from models.synth.camera import pixel_radius

    r = pixel_radius(size, size, centre[0], centre[1])
    return np.clip((np.float32(disc_radius) - r) * np.float32(1 / 1.5) + np.float32(0.5), 0, 1)[..., None]


@dataclass
class Look:
    """The sensor settings of one scene (kept for every frame of a sequence)."""

    lighting: Lighting
    target: float  # median brightness of the disc after exposure, 0..1
    ir_weights: np.ndarray  # [3] BGR mix for IR grayscale
    desaturate: float
    motion_kernel: np.ndarray | None
    blur_sigma: float
    noise: float
    gain: float
    grayscale: bool
    gamma: float
    jpeg_quality: int
    exposure: float | None = None  # fixed after the first frame


def sample_look(rng: np.random.Generator, lighting: Lighting, jpeg_quality: int | None) -> Look:
    """Random sensor settings for ``lighting``; ``jpeg_quality`` None picks one (or none), 0 = off."""
    target = {"normal": rng.uniform(0.38, 0.6), "dim": rng.uniform(0.16, 0.3), "ir": rng.uniform(0.3, 0.5),
              "dark": rng.uniform(0.025, 0.07)}[lighting]  # fmt: skip
    kernel = None
    if rng.random() < (0.5 if lighting == "dark" else 0.15):
        k = int(rng.integers(3, 10 if lighting == "dark" else 7))
        line: np.ndarray = np.zeros((k, k), np.float32)
        line[k // 2, :] = 1.0 / k
        rot = cv2.getRotationMatrix2D((k / 2 - 0.5, k / 2 - 0.5), float(rng.uniform(0, 180)), 1.0)
        line = cv2.warpAffine(line, rot, (k, k))
        kernel = line / max(float(line.sum()), 1e-6)
    if jpeg_quality is None:
        q = int(rng.integers(35, 96)) if rng.random() < 0.8 else 0
        if lighting == "dark":
            q = min(q, 60) if q else 45
    else:
        q = int(jpeg_quality)
    return Look(
        lighting=lighting,
        target=float(target),
        ir_weights=rng.dirichlet([4, 3, 2]).astype(np.float32),
        desaturate=float(rng.uniform(0.2, 0.6))
        if lighting in ("dim", "dark") and rng.random() < 0.5
        else 0.0,
        motion_kernel=kernel,
        blur_sigma=float(rng.uniform(0.35, 1.0)),
        noise={"normal": 0.006, "dim": 0.015, "ir": 0.015, "dark": 0.01}[lighting]
        * float(rng.uniform(0.5, 1.5)),
        gain=float(rng.uniform(3.0, 7.0)) if lighting == "dark" else 1.0,
        grayscale=lighting == "ir" or (lighting == "dark" and rng.random() < 0.6),
        gamma=float(rng.uniform(0.85, 1.15)),
        jpeg_quality=q,
    )


def develop(
    linear: np.ndarray, look: Look, rng: np.random.Generator, mask: np.ndarray, vig: np.ndarray
) -> np.ndarray:
    """Turn the rendered radiance ``[H, W, 3]`` float32 (~0..1.5) into the sensor's BGR uint8 image.

    ``mask`` and ``vig`` are ``[H, W, 1]`` (the image disc, the vignetting); ``rng`` draws the noise.
    """
    if look.exposure is None:
        inside = mask[::4, ::4, 0] > 0.5
        level = float(np.median((linear[::4, ::4] * vig[::4, ::4])[inside])) if inside.any() else 0.5
        look.exposure = look.target / max(level, 1e-4)
    img: np.ndarray = linear * (vig * np.float32(look.exposure))
    if look.lighting == "ir":
        img = cv2.transform(img, look.ir_weights[None, :])
    elif look.desaturate > 0:
        img = img * np.float32(1 - look.desaturate) + img.mean(axis=2, keepdims=True) * np.float32(
            look.desaturate
        )
    if look.motion_kernel is not None:
        img = cv2.filter2D(img, -1, look.motion_kernel)
    img = cv2.GaussianBlur(img, (0, 0), look.blur_sigma)
    if img.ndim == 2:
        img = img[..., None]
    # sensor noise: shot noise grows with the signal, read noise does not; then the gain
    cv2.setRNGSeed(int(rng.integers(2**31 - 1)))
    grain: np.ndarray = np.empty(img.shape, np.float32)
    cv2.randn(grain, np.float64(0.0), np.float64(1.0))  # type: ignore[call-overload]
    img += grain * (
        cv2.sqrt(np.maximum(img, 0) * np.float32(look.noise * 0.05)).reshape(img.shape)
        + np.float32(look.noise)
    )
    if look.gain != 1.0:
        img = img * np.float32(look.gain)
    if look.grayscale and img.shape[2] == 3:
        img = img.mean(axis=2, keepdims=True)
    u8 = cv2.convertScaleAbs(img * mask, alpha=255.0)
    lut = np.clip(((np.arange(256) / 255.0) ** (1.0 / look.gamma)) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    out: np.ndarray = cv2.LUT(u8, lut)
    if out.ndim == 2 or out.shape[2] == 1:
        out = cv2.cvtColor(out.reshape(out.shape[0], out.shape[1]), cv2.COLOR_GRAY2BGR)
    if look.jpeg_quality > 0:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, look.jpeg_quality])
        decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
        if decoded is not None:
            out = decoded
    return out
