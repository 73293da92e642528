"""Synthetic overhead-fisheye scenes with CEPDOF ground truth (see ``API.md`` beside this file).

``SceneRenderer(size, seed).render()`` gives ``(image_bgr, boxes [N, 5], person_ids [N])``;
``render_dataset(out_dir, frames, ...)`` writes JPEGs or an MP4 plus CEPDOF-style COCO JSON.
"""

from __future__ import annotations

from models.synth.camera import FisheyeCamera
from models.synth.dataset import render_dataset
from models.synth.scene import Frame, SceneConfig, SceneRenderer

__all__ = ["FisheyeCamera", "Frame", "SceneConfig", "SceneRenderer", "render_dataset"]
