"""Training of the SARM rotated-YOLO: the loop, checkpoints, schedules, validation and metrics.

``train(TrainConfig(data=[...], val=...))`` is what ``occupancy train`` runs (see ``models.train.loop``).
"""

from __future__ import annotations

from models.train.loop import TrainConfig, TrainResult, train

__all__ = ["TrainConfig", "TrainResult", "train"]
