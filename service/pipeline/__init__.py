"""The per-frame path: detection (batched across cameras), count inside the ROI, annotation, H.264.

No network code here: results go to the hub (``service.hub``), which publishers and the API read.
"""

from service.pipeline.detect import BatchDetector, CameraSlot, DetectWorker, Overlay
from service.pipeline.encode import H264Encoder
from service.pipeline.output import CameraOutput
from service.pipeline.pipeline import Pipeline

__all__ = [
    "BatchDetector",
    "CameraOutput",
    "CameraSlot",
    "DetectWorker",
    "H264Encoder",
    "Overlay",
    "Pipeline",
]
