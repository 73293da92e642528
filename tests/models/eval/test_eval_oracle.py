"""The evaluator agrees with the oracle: pycocotools COCOeval on rasterised rotated boxes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from eval_support import coco_oracle, make_dataset, oracle_ap

from models.data.formats import Dataset, DetectionRecord, load_dataset
from models.eval import evaluate


def _jittered(
    gt: Dataset, rng: np.random.Generator, sigma: tuple, miss: float, extra: int
) -> list[DetectionRecord]:
    """Jittered copies of the gt boxes (some dropped), plus random false positives, random scores."""
    out = []
    for im in gt.images:
        for g in gt.annotations_by_image[im.id]:
            if rng.random() < miss:
                continue
            box = g.bbox + rng.normal(0.0, sigma)
            box[2:4] = np.abs(box[2:4])
            out.append(DetectionRecord(im.id, box, float(rng.random())))
        for _ in range(rng.integers(0, extra + 1)):
            box = np.array([*rng.uniform(50, 950, 2), *rng.uniform(20, 120, 2), rng.uniform(-90, 90)])
            out.append(DetectionRecord(im.id, box, float(rng.random() * 0.7)))
    return out


def _random_gt(rng: np.random.Generator, n_images: int, string_ids: bool) -> Dataset:
    images = {}
    for k in range(n_images):
        anns: list = []
        for _ in range(rng.integers(0, 16)):
            box = [*rng.uniform(100, 900, 2), *rng.uniform(25, 140, 2), rng.uniform(-180, 180)]
            roll = rng.random()
            flags = {"iscrowd": True} if roll < 0.05 else {"ignore": True} if roll < 0.12 else {}
            anns.append((box, flags))
        images[f"img{k:03d}" if string_ids else k + 1] = anns
    return make_dataset(images)


@pytest.mark.parametrize("seed", range(6))
def test_agrees_with_pycocotools_on_random_scenes(seed: int) -> None:
    rng = np.random.default_rng(seed)
    gt = _random_gt(rng, n_images=12, string_ids=bool(seed % 2))
    dt = _jittered(gt, rng, sigma=(4, 4, 5, 5, 6), miss=0.15, extra=4)
    r = evaluate(gt, dt)
    ap, ap50, ap75 = oracle_ap(coco_oracle(gt, dt))
    assert r.ap is not None and r.ap50 is not None
    assert 0.1 < r.ap50 < 0.999  # a non-trivial case
    assert abs(r.ap - ap) < 0.005
    assert abs(r.ap50 - ap50) < 0.005
    assert abs((r.ap75 or 0.0) - ap75) < 0.02


@pytest.mark.parametrize("sigma", [(2, 2, 3, 3, 2), (6, 6, 8, 8, 8)])
def test_agrees_with_pycocotools_on_the_real_frame(real_gt_path: Path, sigma: tuple) -> None:
    gt = load_dataset(real_gt_path)
    assert gt.num_annotations == 89
    rng = np.random.default_rng(7)
    dt = _jittered(gt, rng, sigma=sigma, miss=0.1, extra=10)
    r = evaluate(gt, dt)
    ap, ap50, _ = oracle_ap(coco_oracle(gt, dt))
    assert r.ap is not None and r.ap50 is not None
    assert abs(r.ap - ap) < 0.005
    assert abs(r.ap50 - ap50) < 0.005
    assert 0.3 < r.ap50 < 0.95
