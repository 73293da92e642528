"""A cheap colour descriptor of each person box, for the tracker's appearance cue.

``box_colours(image, boxes)`` -> ``[N, 3 * bands]`` float32: the mean CIE Lab colour of ``bands``
equal slices of each rotated box along its ``h`` axis (OpenCV's 8-bit Lab divided by 255; the L
channel weighted by ``lightness``, since the lighting changes it across a room while the clothes'
chroma stays). Under a ceiling fisheye a person's box points radially; the slices are ordered from
the principal point outwards (the feet are nearer the centre than the head), so the same person gives
the same descriptor wherever they are in the image and whichever way the detector turned the box
(``a`` or ``a + 180``). ``colour_distance(a, b)`` is the mean absolute difference of two sets of
descriptors, ``[T, D]`` x ``[N, D]`` -> ``[T, N]``.

Cost: a fixed grid of ``grid`` points in each box's own frame (the inner ``shrink`` of its sides) is
read from the frame by index (one flat gather from a contiguous frame; no crop, no copy of the
frame), converted to Lab by one ``cv2.cvtColor`` for all boxes and averaged per slice by a sum over
a reshape (``np.bincount`` where the slices are unequal): the same work whatever the resolution or
the box's size. The flat gather and the reshaped sums took the 50-person bench's descriptors from
0.36 to 0.27 ms a frame, the same descriptors to the bit on every box of the development clips.
"""

from __future__ import annotations

import cv2
import numpy as np

from models.boxes import BOX_DIM

Array = np.ndarray


def box_colours(
    image: Array,
    boxes: Array,
    bands: int = 2,
    grid: tuple[int, int] = (6, 12),
    centre: tuple[float, float] | None = None,
    shrink: float = 0.9,
    lightness: float = 0.3,
) -> Array:
    """Mean Lab colours of ``bands`` slices along each box's ``h`` axis.

    Args:
        image: ``[H, W, 3]`` uint8 BGR frame (the working frame; only read).
        boxes: ``[N, 5]`` boxes ``[cx, cy, w, h, degrees clockwise]`` in ``image``'s pixels.
        bands: slices along the ``h`` axis, ordered from the principal point outwards.
        grid: sample points per box across ``w`` and along ``h``.
        centre: the principal point (default: the image centre), which orders the slices.
        shrink: the share of each side sampled (the box's edges hold background).
        lightness: the weight of the L channel against a and b (1: all the same).

    Returns:
        ``[N, 3 * bands]`` float32; a slice with no sample inside the image is 0.

    Chosen on the development clips 8001-8004 (BENCHMARKS.md): 2 slices, L at 0.3 and 0.9 of the
    sides separated one person's descriptors from the others' best of the variants tried (1-4 slices,
    L at 0-1, 0.6-0.9 of the sides).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, BOX_DIM)
    n = len(boxes)
    if not n:
        return np.zeros((0, 3 * bands), dtype=np.float32)
    height, width = image.shape[:2]
    cx0, cy0 = centre if centre is not None else (width / 2.0, height / 2.0)
    rad = np.radians(boxes[:, 4])
    cos, sin = np.cos(rad), np.sin(rad)
    hx, hy = -sin, cos  # the h axis, turned to point away from the principal point
    out_sign = np.where((boxes[:, 0] - cx0) * hx + (boxes[:, 1] - cy0) * hy < 0, -1.0, 1.0)
    gu, gv = grid
    u = (np.arange(gu) + 0.5) / gu - 0.5  # [gu] in (-0.5, 0.5)
    v = (np.arange(gv) + 0.5) / gv - 0.5  # [gv], inwards to outwards
    su = shrink * boxes[:, 2:3] * u[None, :]  # [N, gu] pixels along w
    sv = shrink * boxes[:, 3:4] * v[None, :] * out_sign[:, None]  # [N, gv] pixels along h, outwards
    x = boxes[:, 0, None, None] + su[:, None, :] * cos[:, None, None] + sv[:, :, None] * hx[:, None, None]
    y = boxes[:, 1, None, None] + su[:, None, :] * sin[:, None, None] + sv[:, :, None] * hy[:, None, None]
    xi, yi = np.rint(x).astype(np.int64).reshape(-1), np.rint(y).astype(np.int64).reshape(-1)  # [N*gv*gu]
    valid = (xi >= 0) & (xi < width) & (yi >= 0) & (yi < height)
    np.clip(xi, 0, width - 1, out=xi)
    np.clip(yi, 0, height - 1, out=yi)
    if image.flags.c_contiguous:  # one flat gather (the reshape is a view)
        pixels = np.take(image.reshape(-1, image.shape[2]), yi * width + xi, axis=0)
    else:
        pixels = image[yi, xi]  # [P, 3] gathered samples
    lab = cv2.cvtColor(pixels.reshape(-1, 1, 3), cv2.COLOR_BGR2LAB).reshape(-1, 3).astype(np.float64)
    scale = np.array([lightness / 255.0, 1.0 / 255.0, 1.0 / 255.0])
    if gv % bands == 0:  # equal slices: sums over a reshape
        per = (gv // bands) * gu
        w = valid.astype(np.float64).reshape(n, bands, per)
        sums = np.einsum("nbp,nbpc->nbc", w, lab.reshape(n, bands, per, 3))
        count = w.sum(axis=2)
        out = sums / np.maximum(count, 1.0)[:, :, None] * scale
        return out.reshape(n, bands * 3).astype(np.float32)
    band = np.minimum(np.arange(gv) * bands // gv, bands - 1)  # [gv]
    slot = (np.arange(n)[:, None, None] * bands + band[None, :, None]).repeat(gu, axis=2).reshape(-1)
    counts = np.bincount(slot, weights=valid.astype(np.float64), minlength=n * bands)
    res = np.zeros((n * bands, 3), dtype=np.float64)
    for c in range(3):
        res[:, c] = np.bincount(slot, weights=lab[:, c] * valid, minlength=n * bands) / np.maximum(
            counts, 1.0
        )
    return (res * scale).reshape(n, bands * 3).astype(np.float32)


def colour_distance(a: Array, b: Array) -> Array:
    """``[T, N]`` mean absolute difference of ``[T, D]`` and ``[N, D]`` descriptors."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if not len(a) or not len(b):
        return np.zeros((len(a), len(b)))
    return np.abs(a.reshape(len(a), 1, -1) - b.reshape(1, len(b), -1)).mean(axis=2)
