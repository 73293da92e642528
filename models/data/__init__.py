"""Datasets: file formats of the CEPDOF family (``models.data.formats``) and, beside it, the
synthetic renderer and training data loading."""

from __future__ import annotations

from models.data.formats import (
    Dataset,
    DetectionRecord,
    GroundTruth,
    ImageId,
    ImageRecord,
    dataset_dict,
    detection_dicts,
    load_dataset,
    load_detections,
    write_dataset,
    write_detections,
)

__all__ = [
    "Dataset",
    "DetectionRecord",
    "GroundTruth",
    "ImageId",
    "ImageRecord",
    "dataset_dict",
    "detection_dicts",
    "load_dataset",
    "load_detections",
    "write_dataset",
    "write_detections",
]
