"""Where a detector fails: recall by person size, by position in the fisheye disc and by image
condition (the renderer's lighting), with misses split into *loose* and *missed*.

At a confidence threshold ``conf`` the confident detections of an image are matched greedily to its
ground truths at IoU 0.5 (the matching of ``evaluate``'s precision and recall). A ground truth is
*found* when matched, *loose* when not matched but some confident detection overlaps it with IoU of
at least 0.3 (a person seen, a box badly fitted: size, angle or centre), and *missed* otherwise.
Crowd and ignored ground truths are left out, and so are detections matched to them.

Groups:
- size: ``sqrt(w * h)`` of the ground-truth box in image pixels, in ``SIZE_EDGES_PX`` bins;
- radius: the box centre's distance from the disc centre over the disc radius, in ``RADIUS_EDGES``
  bins (the disc from the renderer's ``render.principal_point`` and ``render.disc_radius_px``, else
  the image centre and half its shorter side);
- condition: an image's ``render.lighting`` (or a top-level ``condition``) in the annotation file;
  precision is given per condition too (a detection belongs to its image's condition);
- visibility: an annotation's ``visibility`` (the renderer's share of the box's pixels that show the
  person), in ``VISIBILITY_EDGES`` bins; only for ground truths that have one.

``load_render_metadata`` reads the conditions, discs and visibilities from a COCO-style file.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from models.data.formats import Dataset, DetectionRecord, ImageId
from models.eval.protocol import match, overlaps, sort_image

SIZE_EDGES_PX: tuple[float, ...] = (16, 24, 32, 48, 64, 96)
"""Upper edges of the size bins, ``sqrt(w * h)`` in image pixels (a last bin holds the rest)."""
RADIUS_EDGES: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8)
"""Upper edges of the radius bins, as fractions of the disc radius (a last bin holds the rest)."""
VISIBILITY_EDGES: tuple[float, ...] = (0.15, 0.25, 0.35, 0.5)
"""Upper edges of the visibility bins (an unoccluded person's box is about half person)."""
MATCH_IOU = 0.5
LOOSE_IOU = 0.3


@dataclass(frozen=True)
class Disc:
    """The fisheye image disc of one image: centre ``(cx, cy)`` and ``radius``, in image pixels."""

    cx: float
    cy: float
    radius: float


@dataclass
class GroupStats:
    """Counts of one group: ground truths found / loose / missed; confident detections and how many
    of them matched (``dt``/``tp`` only for condition groups, 0 elsewhere)."""

    gt: int = 0
    found: int = 0
    loose: int = 0
    missed: int = 0
    dt: int = 0
    tp: int = 0

    def add(self, found: bool, overlap: float) -> None:
        """Count one ground truth: matched (``found``), else by its best ``overlap`` (IoU)."""
        self.gt += 1
        if found:
            self.found += 1
        elif overlap >= LOOSE_IOU:
            self.loose += 1
        else:
            self.missed += 1

    def as_dict(self, with_precision: bool) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "gt": self.gt,
            "recall": self.found / self.gt if self.gt else None,
            "loose": self.loose / self.gt if self.gt else None,
            "missed": self.missed / self.gt if self.gt else None,
        }
        if with_precision:
            doc["dt"] = self.dt
            doc["precision"] = self.tp / self.dt if self.dt else None
        return doc


@dataclass
class Breakdown:
    """``breakdown``'s result; group names are bin labels (``"<16"``, ``"16-24"``, ``">=96"``,
    ``"0.0-0.2"``, ...) or condition names."""

    conf: float
    by_size: dict[str, GroupStats]
    by_radius: dict[str, GroupStats]
    by_condition: dict[str, GroupStats]
    by_visibility: dict[str, GroupStats] = field(default_factory=dict)
    """Empty when no ground truth has a visibility."""

    def summary(self) -> dict[str, Any]:
        """A JSON-ready dict: ``{"conf", "size": {...}, "radius": {...}, "condition": {...}}``, and
        ``"visibility": {...}`` when there are visibilities."""
        doc = {
            "conf": self.conf,
            "size": {k: v.as_dict(False) for k, v in self.by_size.items()},
            "radius": {k: v.as_dict(False) for k, v in self.by_radius.items()},
            "condition": {k: v.as_dict(True) for k, v in self.by_condition.items()},
        }
        if self.by_visibility:
            doc["visibility"] = {k: v.as_dict(False) for k, v in self.by_visibility.items()}
        return doc


@dataclass(frozen=True)
class RenderMetadata:
    """What a renderer's annotation file says beyond the boxes: each image's condition and disc,
    and each annotation's visibility (keyed by annotation id)."""

    conditions: dict[ImageId, str] = field(default_factory=dict)
    discs: dict[ImageId, Disc] = field(default_factory=dict)
    visibility: dict[int | str, float] = field(default_factory=dict)


def bin_labels(edges: Sequence[float], digits: int = 0) -> list[str]:
    """Labels of the bins below, between and above ``edges``: ``["<a", "a-b", ..., ">=z"]``."""
    f = [f"{e:.{digits}f}" for e in edges]
    return [f"<{f[0]}", *(f"{a}-{b}" for a, b in itertools.pairwise(f)), f">={f[-1]}"]


def _bins(values: np.ndarray, edges: Sequence[float]) -> np.ndarray:
    return np.searchsorted(np.asarray(edges, dtype=np.float64), values, side="right")


def breakdown(
    gt: Dataset,
    detections: Sequence[DetectionRecord],
    *,
    conf: float,
    conditions: Mapping[ImageId, str] | None = None,
    discs: Mapping[ImageId, Disc] | None = None,
    visibility: Mapping[int | str, float] | None = None,
) -> Breakdown:
    """Recall by size, radius, condition and visibility at ``conf`` (see the module docstring).

    ``detections`` must name images of ``gt`` (``Dataset.match_image_id``; others are skipped, as
    ``evaluate`` has refused them already). ``conditions`` maps image ids to a condition name
    (images without one are ``"unknown"``); ``discs`` gives each image's disc; ``visibility`` maps
    annotation ids to their visibility.
    """
    size_labels, radius_labels = bin_labels(SIZE_EDGES_PX), bin_labels(RADIUS_EDGES, 1)
    visibility_labels = bin_labels(VISIBILITY_EDGES, 2)
    visibility = visibility or {}
    by_size = {k: GroupStats() for k in size_labels}
    by_radius = {k: GroupStats() for k in radius_labels}
    by_visibility = {k: GroupStats() for k in visibility_labels}
    by_condition: dict[str, GroupStats] = {}
    by_image: dict[ImageId, list[DetectionRecord]] = {image.id: [] for image in gt.images}
    for det in detections:
        key = gt.match_image_id(det.image_id)
        if key is not None and det.score >= conf:
            by_image[key].append(det)

    for image in gt.images:
        anns = gt.annotations_by_image.get(image.id, [])
        dets = by_image[image.id]
        crowd = np.array([a.iscrowd for a in anns], dtype=bool)
        ignore = np.array([a.ignore for a in anns], dtype=bool) | crowd
        gt_boxes = gt.boxes(image.id)
        dt_boxes = np.array([d.bbox for d in dets], dtype=np.float64).reshape(-1, 5)
        scores = np.array([d.score for d in dets], dtype=np.float64)
        dt_order, gt_order = sort_image(scores, crowd, ignore, max_dets=max(len(dets), 1))
        ious = overlaps(dt_boxes[dt_order], gt_boxes[gt_order], crowd[gt_order])  # [D, G]
        m = match(ious, scores[dt_order], crowd[gt_order], ignore[gt_order], np.array([MATCH_IOU]))
        taken = m.gt_matched[0]  # [G] in gt_order
        best = ious.max(axis=0) if len(dets) else np.zeros(len(anns))  # [G]

        group = by_condition.setdefault((conditions or {}).get(image.id, "unknown"), GroupStats())
        group.dt += int(np.count_nonzero(~m.dt_ignored[0]))
        group.tp += int(np.count_nonzero(m.dt_matched[0] & ~m.dt_ignored[0]))

        disc = (discs or {}).get(image.id) or _default_disc(image.width, image.height, gt_boxes)
        regular = ~ignore[gt_order]
        boxes = gt_boxes[gt_order][regular]
        found, best = taken[regular], best[regular]
        sizes = np.sqrt(np.clip(boxes[:, 2] * boxes[:, 3], 0, None))
        radii = np.hypot(boxes[:, 0] - disc.cx, boxes[:, 1] - disc.cy) / max(disc.radius, 1e-9)
        shown = np.array(
            [
                visibility.get(anns[i].id, np.nan) if anns[i].id is not None else np.nan
                for i in gt_order[regular]
            ],
            dtype=np.float64,
        )
        for is_found, overlap, s, r, v, has_v in zip(
            found,
            best,
            _bins(sizes, SIZE_EDGES_PX),
            _bins(radii, RADIUS_EDGES),
            _bins(shown, VISIBILITY_EDGES),
            ~np.isnan(shown),
            strict=True,
        ):
            groups = [by_size[size_labels[s]], by_radius[radius_labels[r]], group]
            if has_v:
                groups.append(by_visibility[visibility_labels[v]])
            for stats in groups:
                stats.add(bool(is_found), float(overlap))
    kept_visibility = by_visibility if any(g.gt for g in by_visibility.values()) else {}
    return Breakdown(float(conf), by_size, by_radius, dict(sorted(by_condition.items())), kept_visibility)


def _default_disc(width: int, height: int, boxes: np.ndarray) -> Disc:
    if width > 0 and height > 0:
        return Disc(width / 2, height / 2, min(width, height) / 2)
    if len(boxes):
        right, bottom = float(boxes[:, 0].max()), float(boxes[:, 1].max())
        return Disc(right / 2, bottom / 2, max(min(right, bottom) / 2, 1.0))
    return Disc(0.0, 0.0, 1.0)


def load_render_metadata(path: str | Path) -> RenderMetadata:
    """Conditions and discs of a COCO-style annotation file's images, and its annotations'
    visibilities (see the module docstring); what is missing is left out. Any other kind of source
    (a HABBOF folder, an unreadable file) gives empty maps."""
    p = Path(path)
    if p.is_dir():
        p = p / "annotations.json"
    if not p.is_file():
        return RenderMetadata()
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return RenderMetadata()
    if not isinstance(doc, dict):
        return RenderMetadata()
    found = RenderMetadata()
    for raw in doc.get("images", []):
        if not isinstance(raw, dict) or "id" not in raw:
            continue
        render = raw.get("render")
        if not isinstance(render, dict):
            render = {}
        condition = render.get("lighting", raw.get("condition"))
        if isinstance(condition, str):
            found.conditions[raw["id"]] = condition
        centre, radius = render.get("principal_point"), render.get("disc_radius_px")
        if isinstance(centre, list) and len(centre) == 2 and isinstance(radius, (int, float)):
            found.discs[raw["id"]] = Disc(float(centre[0]), float(centre[1]), float(radius))
    for raw in doc.get("annotations", []):
        if isinstance(raw, dict) and "id" in raw and isinstance(raw.get("visibility"), (int, float)):
            found.visibility[raw["id"]] = float(raw["visibility"])
    return found


def format_breakdown(result: Breakdown) -> str:
    """Aligned text tables of ``result``: one per grouping, a row per group."""
    lines = [f"at conf {result.conf:g}: found = matched at IoU {MATCH_IOU}, loose = best IoU >= {LOOSE_IOU}"]
    for title, groups, with_precision in (
        ("size sqrt(wh) px", result.by_size, False),
        ("radius / disc", result.by_radius, False),
        ("condition", result.by_condition, True),
        ("visibility", result.by_visibility, False),
    ):
        if not groups:
            continue
        head = f"{title:<18} {'gt':>6} {'recall':>7} {'loose':>7} {'missed':>7}"
        lines += ["", head + (f" {'dt':>6} {'prec.':>7}" if with_precision else "")]
        for name, stats in groups.items():
            if not stats.gt and not stats.dt:
                continue
            d = stats.as_dict(with_precision)
            row = f"{name:<18} {d['gt']:>6} {_pct(d['recall'])} {_pct(d['loose'])} {_pct(d['missed'])}"
            lines.append(row + (f" {d['dt']:>6} {_pct(d['precision'])}" if with_precision else ""))
    return "\n".join(lines)


def _pct(value: float | None) -> str:
    return f"{'n/a':>7}" if value is None else f"{value:>7.3f}"
