"""Training-time augmentation of fisheye frames and their rotated boxes (numpy / OpenCV).

Images are ``[H, W, 3]`` uint8 RGB (the network-input order ``models.preprocess.letterbox`` gives); boxes are ``[N, 5]`` float32 ``[cx, cy, w, h, degrees clockwise]``
in the image's pixels. Every geometric transform here is a similarity (rotation, uniform scale,
reflection) given as a 2x3 affine matrix ``M`` acting on pixel coordinates, and
``transform_boxes`` maps boxes through the same ``M`` exactly, so image and labels never disagree.

In an overhead fisheye image, turning the frame by any angle about the disc's centre yields another
valid frame (people still stand radially), which is why rotation is drawn from the full circle.

The photometric part (``jitter_hsv``, ``simulate_low_light``) reproduces the thesis's colour
augmentation and the CEPDOF low-light cases (IR-lit grayscale, dark frames with sensor noise, blur,
compression artefacts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

Matrix = np.ndarray
"""A ``[2, 3]`` float64 affine matrix mapping ``(x, y, 1)`` to ``(x', y')`` in continuous pixel
coordinates (pixel ``(i, j)`` covers ``[i, i+1) x [j, j+1)``; the image centre is ``(W/2, H/2)``)."""


def identity_matrix() -> Matrix:
    return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def compose(second: Matrix, first: Matrix) -> Matrix:
    """The matrix of ``first`` followed by ``second`` (both ``[2, 3]``)."""
    a = np.vstack([second, [0.0, 0.0, 1.0]])
    b = np.vstack([first, [0.0, 0.0, 1.0]])
    return (a @ b)[:2]


def rotation_matrix(angle_deg: float, centre: tuple[float, float], scale: float = 1.0) -> Matrix:
    """Turn by ``angle_deg`` clockwise on screen (y down) about ``centre``, scaling by ``scale``."""
    rad = math.radians(angle_deg)
    c, s = scale * math.cos(rad), scale * math.sin(rad)
    cx, cy = centre
    # p' = centre + scale * R(angle) (p - centre), R = [[cos, -sin], [sin, cos]] (clockwise, y down)
    return np.array([[c, -s, cx - c * cx + s * cy], [s, c, cy - s * cx - c * cy]])


def flip_matrix(width: int, height: int, horizontal: bool, vertical: bool) -> Matrix:
    """Mirror an image of ``width x height`` pixels left-right and/or top-bottom."""
    sx, sy = (-1.0 if horizontal else 1.0), (-1.0 if vertical else 1.0)
    tx = float(width) if horizontal else 0.0
    ty = float(height) if vertical else 0.0
    return np.array([[sx, 0.0, tx], [0.0, sy, ty]])


def transform_boxes(boxes: np.ndarray, matrix: Matrix) -> np.ndarray:
    """Map ``[N, 5]`` boxes through the similarity ``matrix`` (``[2, 3]``) -> ``[N, 5]`` float32.

    Centres are transformed as points; sides scale by ``sqrt(|det|)``; the angle follows the image
    of the box's ``h`` axis, so a reflection turns ``angle`` into ``-angle`` and a rotation by ``a``
    adds ``a``. The angle is returned in ``[-90, 90)``.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    lin, shift = matrix[:, :2], matrix[:, 2]
    centres = boxes[:, :2] @ lin.T + shift
    scale = math.sqrt(abs(float(np.linalg.det(lin))))
    rad = np.deg2rad(boxes[:, 4])
    axis_h = np.stack([-np.sin(rad), np.cos(rad)], axis=1) @ lin.T  # image of the h axis
    angle = np.rad2deg(np.arctan2(-axis_h[:, 0], axis_h[:, 1]))
    angle = np.remainder(angle + 90.0, 180.0) - 90.0
    out = np.empty_like(boxes)
    out[:, :2] = centres
    out[:, 2:4] = boxes[:, 2:4] * scale
    out[:, 4] = angle
    return out.astype(np.float32)


def warp(image: np.ndarray, matrix: Matrix, size: tuple[int, int] | None = None) -> np.ndarray:
    """Apply ``matrix`` to ``image`` (``[H, W, C]``), output ``size = (width, height)`` (default same)."""
    h, w = image.shape[:2]
    out_w, out_h = size if size is not None else (w, h)
    # OpenCV puts pixel centres at integer coordinates: conjugate by a half-pixel shift.
    to_index = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5]])
    from_index = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5]])
    m = compose(to_index, compose(matrix, from_index))
    return cv2.warpAffine(
        image, m, (out_w, out_h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )


def keep_inside(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """Boolean ``[N]``: boxes whose centre lies inside the ``width x height`` image."""
    x, y = boxes[:, 0], boxes[:, 1]
    return (x >= 0) & (x < width) & (y >= 0) & (y < height) & (boxes[:, 2] > 1) & (boxes[:, 3] > 1)


def jitter_hsv(image: np.ndarray, hue: float, saturation: float, value: float) -> np.ndarray:
    """Shift hue by ``hue`` (OpenCV units, 180 per turn) and scale saturation and value (uint8 RGB)."""
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    idx = np.arange(256, dtype=np.float32)
    lut_h = np.remainder(idx + hue, 180.0).astype(np.uint8)
    lut_s = np.clip(idx * saturation, 0, 255).astype(np.uint8)
    lut_v = np.clip(idx * value, 0, 255).astype(np.uint8)
    h, s, v = cv2.split(hsv)
    hsv = cv2.merge([cv2.LUT(h, lut_h), cv2.LUT(s, lut_s), cv2.LUT(v, lut_v)])
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def gamma_darken(image: np.ndarray, gamma: float, gain: float) -> np.ndarray:
    """``255 * gain * (x / 255) ** gamma`` per pixel (``gamma > 1`` and ``gain < 1`` darken)."""
    lut = np.clip(255.0 * gain * (np.arange(256) / 255.0) ** gamma, 0, 255).astype(np.uint8)
    return cv2.LUT(image, lut)


def infrared_look(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Grayscale frame as an IR-lit camera gives, slightly tinted, contrast-boosted."""
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    gray = np.clip((gray - gray.mean()) * rng.uniform(1.0, 1.4) + gray.mean(), 0, 255)
    tint = rng.uniform(0.95, 1.05, size=3).astype(np.float32)
    return np.clip(gray[..., None] * tint, 0, 255).astype(np.uint8)


def sensor_noise(image: np.ndarray, rng: np.random.Generator, sigma: float, photons: float) -> np.ndarray:
    """Shot (Poisson, ``photons`` per full-scale level) plus read (Gaussian ``sigma``) noise."""
    x = image.astype(np.float32) / 255.0
    if photons > 0:
        x = rng.poisson(x * photons).astype(np.float32) / photons
    x = x + rng.normal(0.0, sigma / 255.0, size=x.shape).astype(np.float32)
    return np.clip(x * 255.0, 0, 255).astype(np.uint8)


def blur(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Gaussian defocus or a linear motion blur of a random direction (3-7 px)."""
    k = int(rng.choice([3, 5, 7]))
    if rng.random() < 0.5:
        return cv2.GaussianBlur(image, (k, k), 0)
    line = np.zeros((k, k), np.float32)
    line[k // 2, :] = 1.0 / k
    rot = cv2.getRotationMatrix2D((k / 2 - 0.5, k / 2 - 0.5), float(rng.uniform(0, 180)), 1.0)
    kernel = np.asarray(cv2.warpAffine(line, rot, (k, k)), dtype=np.float32)
    kernel /= max(float(kernel.sum()), 1e-6)
    return cv2.filter2D(image, -1, kernel)


def jpeg_artefacts(image: np.ndarray, quality: int) -> np.ndarray:
    """Round-trip through JPEG at ``quality`` (1-100)."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
    return image if decoded is None else np.asarray(decoded)


def simulate_low_light(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One random low-light rendering of a normally lit frame (CEPDOF IRill / All-off / IRfilter)."""
    out = image
    if rng.random() < 0.5:
        out = infrared_look(out, rng)
    out = gamma_darken(out, gamma=float(rng.uniform(1.2, 2.6)), gain=float(rng.uniform(0.25, 0.9)))
    out = sensor_noise(out, rng, sigma=float(rng.uniform(1.0, 8.0)), photons=float(rng.uniform(30.0, 255.0)))
    if rng.random() < 0.5:
        out = blur(out, rng)
    if rng.random() < 0.6:
        out = jpeg_artefacts(out, int(rng.integers(15, 70)))
    return out


@dataclass(frozen=True)
class AugmentConfig:
    """Probabilities and ranges of the random augmentation (defaults: the training recipe)."""

    rotate: bool = True
    """Turn by an angle drawn uniformly from [0, 360) degrees about the image centre."""
    scale: tuple[float, float] = (0.75, 1.25)
    """Uniform zoom range about the centre."""
    hflip: float = 0.5
    vflip: float = 0.5
    hsv: tuple[float, float, float] = (8.0, 0.4, 0.35)
    """Max hue shift (OpenCV units), max relative saturation and value change."""
    colour: float = 0.8
    """Probability of the HSV jitter."""
    low_light: float = 0.25
    """Probability of the low-light simulation."""
    grayscale: float = 0.05
    """Probability of a plain grayscale frame (apart from the low-light IR look)."""


def random_geometry(size: tuple[int, int], cfg: AugmentConfig, rng: np.random.Generator) -> Matrix:
    """A random similarity for a ``(width, height)`` image: flips, then rotation+scale about the centre."""
    w, h = size
    m = flip_matrix(w, h, horizontal=rng.random() < cfg.hflip, vertical=rng.random() < cfg.vflip)
    angle = float(rng.uniform(0.0, 360.0)) if cfg.rotate else 0.0
    scale = float(rng.uniform(*cfg.scale))
    return compose(rotation_matrix(angle, (w / 2.0, h / 2.0), scale), m)


def random_photometric(image: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Colour jitter, occasional grayscale and occasional low-light simulation (uint8 RGB)."""
    out = image
    if rng.random() < cfg.colour:
        dh, ds, dv = cfg.hsv
        out = jitter_hsv(
            out,
            hue=float(rng.uniform(-dh, dh)),
            saturation=float(rng.uniform(1 - ds, 1 + ds)),
            value=float(rng.uniform(1 - dv, 1 + dv)),
        )
    if rng.random() < cfg.grayscale:
        out = cv2.cvtColor(cv2.cvtColor(out, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)
    if rng.random() < cfg.low_light:
        out = simulate_low_light(out, rng)
    return out


def augment(
    image: np.ndarray, boxes: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Random geometry + photometry: ``([H, W, 3] uint8, [N, 5 or more])`` -> same shapes (``N`` may
    shrink; columns after the fifth are carried unchanged).

    Boxes whose centre leaves the image after zooming in are dropped.
    """
    h, w = image.shape[:2]
    m = random_geometry((w, h), cfg, rng)
    out = warp(image, m)
    moved = np.array(boxes, dtype=np.float32, copy=True).reshape(len(boxes), -1) if len(boxes) else boxes
    if len(boxes):
        moved[:, :5] = transform_boxes(moved[:, :5], m)  # extra columns (an ignore flag) ride along
        moved = moved[keep_inside(moved, w, h)]
    return random_photometric(out, cfg, rng), moved
