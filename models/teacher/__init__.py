"""The fisheye teacher: a COCO-trained person detector (NanoDet, shipped as ONNX) run rotate-and-detect.

``load_teacher()`` gives a detector with the same ``detect`` / ``detect_batch`` as
``models.Detector`` (rotated boxes ``[cx, cy, w, h, degrees clockwise]`` in frame pixels, after
ONMS at its counting threshold). It is about 10x slower than the SARM model and more accurate on
real cameras; ``occupancy label`` uses it to pseudo-label frames. ``convert.py`` (build time only)
made the ONNX file from the npm package; ``weights/PROVENANCE.md`` says how and under which licences.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from models.teacher.teacher import FisheyeTeacher, TeacherConfig, TeacherMeta
from models.teacher.windows import Disc

__all__ = ["Disc", "FisheyeTeacher", "TeacherConfig", "TeacherMeta", "load_teacher"]


def load_teacher(
    conf_threshold: float | None = None,
    nms_threshold: float | None = None,
    *,
    threads: int | None = None,
    box_merge: bool = True,
    **overrides: Any,
) -> FisheyeTeacher:
    """The shipped teacher with its tuned parameters; ``None`` thresholds keep the tuned ones.

    ``overrides`` are other ``TeacherConfig`` fields (``rotations=16`` ...). Raises ``ValueError`` for
    a bad parameter and ``models.WeightsError`` for a missing or damaged model file.
    """
    config = replace(TeacherConfig(), box_merge=box_merge, **overrides)
    if conf_threshold is not None:
        config = replace(
            config, conf_threshold=conf_threshold, min_score=min(config.min_score, conf_threshold)
        )
    if nms_threshold is not None:
        config = replace(config, nms_threshold=nms_threshold)
    return FisheyeTeacher(config, threads=threads)
