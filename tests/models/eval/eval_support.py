"""Fixtures for the evaluator tests: the pycocotools oracle, small dataset builders, and the real
labelled frame (``real_gt_path``, from ``tests/support/real_data.py``: skips when it is absent)."""

from __future__ import annotations

import contextlib
import io
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))

from real_data import real_gt_path  # noqa: F401 - a fixture, exported to conftest.py

from models.boxes import box_corners
from models.data.formats import Dataset, DetectionRecord, GroundTruth, ImageRecord


def make_dataset(images: dict, size: tuple[int, int] = (1000, 1000)) -> Dataset:
    """``{image_id: [(box5, {"iscrowd":..., "ignore":...}) or box5, ...]}`` -> Dataset."""
    records, by_image = [], {}
    for image_id, anns in images.items():
        records.append(ImageRecord(image_id, f"{image_id}.jpg", size[0], size[1]))
        gts = []
        for k, ann in enumerate(anns):
            box, flags = ann if isinstance(ann, tuple) else (ann, {})
            gts.append(GroundTruth(image_id, np.asarray(box, dtype=np.float64), id=k + 1, **flags))
        by_image[image_id] = gts
    return Dataset(records, by_image)


def dets(*items: tuple) -> list[DetectionRecord]:
    """``(image_id, box5, score)`` tuples -> detections."""
    return [DetectionRecord(i, np.asarray(b, dtype=np.float64), float(s)) for i, b, s in items]


def _rle(box: np.ndarray, scale: float, height: int, width: int) -> dict:
    from pycocotools import mask as mask_utils

    corners = box_corners(torch.as_tensor(box, dtype=torch.float64)).numpy() * scale  # [4, 2]
    return mask_utils.frPyObjects([corners.reshape(-1).tolist()], height, width)[0]


def coco_oracle(gt: Dataset, detections: Sequence[DetectionRecord], scale: float = 64.0) -> np.ndarray:
    """pycocotools COCOeval (iouType='segm') with every rotated box rasterised at ``scale`` x.

    Returns COCO's ``precision`` array ``[T, R]`` (one category, area 'all', maxDets 100). The
    ``ignore`` flag, which stock ``_prepare`` overwrites with ``iscrowd``, is put back afterwards so
    that it acts as COCO's ``_ignore``.
    """
    from pycocotools import mask as mask_utils
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    size = {}
    images, annotations = [], []
    ann_id = 1
    for im in gt.images:
        h, w = int(im.height * scale) + 1, int(im.width * scale) + 1
        size[im.id] = (h, w)
        images.append({"id": im.id, "width": w, "height": h})
        for g in gt.annotations_by_image[im.id]:
            rle = _rle(g.bbox, scale, h, w)
            annotations.append(
                {
                    "id": ann_id,
                    "image_id": im.id,
                    "category_id": 1,
                    "segmentation": rle,
                    "area": float(mask_utils.area(rle)),
                    "iscrowd": int(g.iscrowd),
                    "oracle_ignore": bool(g.ignore),
                }
            )
            ann_id += 1
    coco_gt = COCO()
    coco_gt.dataset = {
        "images": images,
        "annotations": annotations,
        "categories": [{"id": 1, "name": "person"}],
    }
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt.createIndex()
        results = [
            {
                "image_id": d.image_id,
                "category_id": 1,
                "score": d.score,
                "segmentation": _rle(d.bbox, scale, *size[d.image_id]),
            }
            for d in detections
        ]
        coco_dt = coco_gt.loadRes(results) if results else COCO()

        class _Eval(COCOeval):
            def _prepare(self) -> None:
                super()._prepare()
                for anns in self._gts.values():
                    for a in anns:
                        a["ignore"] = bool(a["iscrowd"]) or a["oracle_ignore"]

        ev = _Eval(coco_gt, coco_dt, iouType="segm")
        ev.evaluate()
        ev.accumulate()
    return ev.eval["precision"][:, :, 0, 0, 2]


def oracle_ap(precision: np.ndarray) -> tuple[float, float, float]:
    def mean(p: np.ndarray) -> float:
        return float(p[p > -1].mean()) if (p > -1).any() else -1.0

    return mean(precision), mean(precision[0]), mean(precision[5])
