"""The shipped default weights load and find people on freshly rendered frames."""

from __future__ import annotations

import numpy as np

from models.data.formats import Dataset, DetectionRecord, GroundTruth, ImageRecord
from models.detector import DEFAULT_WEIGHTS, load_detector
from models.eval import evaluate
from models.synth import SceneConfig, SceneRenderer

AP50_BAR = 0.4
"""The shipped model (``sarm-nanodet`` version 3) measured AP50 0.66 on 200 held-out rendered
frames (models/weights/README.md); the bars leave a margin for platform differences and for these
four frames alone."""


def test_default_weights_are_small_and_carry_their_recipe() -> None:
    assert DEFAULT_WEIGHTS.stat().st_size < 30 * 1024 * 1024
    detector = load_detector()
    meta = detector.meta
    assert meta.variant == "sarm-nanodet"
    assert meta.input_size % 32 == 0
    assert 0.0 < meta.conf_threshold < 1.0
    assert meta.recipe["command"].startswith("occupancy train ")
    assert meta.metrics["test_ap50"] > 0.6 and meta.metrics["test_dark_ap50"] > 0.5


def test_default_weights_detect_people_on_a_fresh_rendered_frame() -> None:
    detector = load_detector()
    renderer = SceneRenderer(SceneConfig(size=608, lighting="normal", people=(4, 10)), seed=424242)
    images, annotations, detections = [], {}, []
    for k in range(4):
        image, boxes, _ = renderer.render()
        image_id = f"fresh_{k}"
        images.append(ImageRecord(image_id, f"{image_id}.jpg", image.shape[1], image.shape[0]))
        annotations[image_id] = [GroundTruth(image_id, np.asarray(b, np.float64)) for b in boxes]
        found = detector.detect(image)
        detections += [
            DetectionRecord(image_id, np.asarray(b, np.float64), float(s))
            for b, s in zip(found.boxes, found.scores, strict=True)
        ]
    result = evaluate(Dataset(images, annotations), detections, conf=detector.conf_threshold)
    assert result.gt > 10
    assert result.ap50 is not None and result.ap50 > AP50_BAR
    assert result.count_mae is not None and result.count_mae < 4.0
