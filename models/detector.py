"""``load_detector()`` and ``Detector.detect()``: frames in, people's rotated boxes out.

Per batch of frames: letterbox each to the square input (optionally blacking out everything outside
the fisheye disc), one forward pass through the backend, decode (equation 2), confidence threshold,
ONMS per frame, the kept boxes refitted to the candidates they suppressed (``models.box_merge``; the
kept set and so the count are ONMS's), and mapped back to each frame's original pixels. The counting and
ONMS thresholds come from the weights' metadata, so a count is reproducible from the weights file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from models.backends import Backend, make_backend
from models.box_merge import suppress
from models.decode import decode_outputs
from models.errors import WeightsError
from models.net import RotatedYolo, build_model
from models.preprocess import Letterbox, disc_mask, letterbox, to_tensor
from models.weights import WeightsMeta, load_weights

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "default.pt"
"""The shipped weights, used when ``load_detector`` gets no file."""

MAX_CANDIDATES = 3000
"""At most this many boxes (the best-scoring) per frame enter ONMS."""


@dataclass(frozen=True)
class Detections:
    """People found in one frame.

    Attributes:
        boxes: ``[N, 5]`` float32 ``[cx, cy, w, h, degrees clockwise]`` in original frame pixels.
        scores: ``[N]`` float32 confidences, highest first.
    """

    boxes: np.ndarray
    scores: np.ndarray

    def __len__(self) -> int:
        return int(self.scores.shape[0])


class Detector:
    """A ready-to-run detector. Build it with ``load_detector`` or ``Detector.from_model``.

    Attributes:
        meta: the weights' metadata; input_size: square input side in pixels;
        conf_threshold: counting threshold; nms_threshold: ONMS rotated-IoU threshold;
        mask_disc: whether pixels outside the frame's inscribed circle are blacked out;
        box_merge: whether kept boxes are refitted to their ONMS clusters (``models.box_merge``);
        radial_angles: whether boxes away from the disc centre take the radial angle before ONMS
        (``models.boxes.snap_to_radial``; off for overhead cameras that are not fisheye).
    """

    def __init__(
        self,
        backend: Backend,
        meta: WeightsMeta,
        *,
        input_size: int,
        conf_threshold: float,
        nms_threshold: float,
        mask_disc: bool = False,
        box_merge: bool = True,
        radial_angles: bool = True,
    ) -> None:
        if input_size % 32 or input_size <= 0:
            raise ValueError(f"input_size must be a positive multiple of 32, got {input_size}")
        if not 0.0 <= conf_threshold <= 1.0:
            raise ValueError(f"conf_threshold must be in [0, 1], got {conf_threshold}")
        self.backend = backend
        self.meta = meta
        self.input_size = input_size
        self.conf_threshold = conf_threshold
        self.nms_threshold = nms_threshold
        self.mask_disc = mask_disc
        self.box_merge = box_merge
        self.radial_angles = radial_angles
        self.anchors = torch.tensor(meta.anchors, dtype=torch.float32)
        self.strides = tuple(meta.strides)
        self._masks: dict[tuple[int, int], np.ndarray] = {}

    @staticmethod
    def from_model(
        model: RotatedYolo,
        *,
        input_size: int | None = None,
        conf_threshold: float = 0.3,
        nms_threshold: float = 0.45,
        backend: str = "torch",
        device: str = "cpu",
        mask_disc: bool = False,
        box_merge: bool = True,
        radial_angles: bool = True,
        meta: WeightsMeta | None = None,
    ) -> Detector:
        """A detector running ``model`` (its weights as they are now; the model is copied)."""
        size = input_size or model.input_size
        meta = meta or WeightsMeta.for_model(
            model, conf_threshold=conf_threshold, nms_threshold=nms_threshold
        )
        return Detector(
            make_backend(backend, model, size, device),
            meta,
            input_size=size,
            conf_threshold=conf_threshold,
            nms_threshold=nms_threshold,
            mask_disc=mask_disc,
            box_merge=box_merge,
            radial_angles=radial_angles,
        )

    def _prepare(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, Letterbox]:
        if not isinstance(frame_bgr, np.ndarray) or frame_bgr.dtype != np.uint8 or frame_bgr.ndim != 3:
            raise ValueError("a frame must be a [H, W, 3] uint8 BGR numpy array")
        image, box = letterbox(frame_bgr, self.input_size)
        if self.mask_disc:
            key = frame_bgr.shape[:2]
            mask = self._masks.get(key)
            if mask is None:
                mask = self._masks.setdefault(key, ~disc_mask(box))
            image[mask] = 0
        return image, box

    def detect(self, frame_bgr: np.ndarray) -> Detections:
        """People in one ``[H, W, 3]`` uint8 BGR frame (boxes in its own pixels)."""
        return self.detect_batch([frame_bgr])[0]

    def detect_batch(self, frames: list[np.ndarray]) -> list[Detections]:
        """People in each frame, with one forward pass for all (frames may differ in size)."""
        if not frames:
            return []
        prepared = [self._prepare(f) for f in frames]
        x = to_tensor([image for image, _ in prepared])
        raw = self.backend(x)
        with torch.inference_mode():
            return [self._postprocess(raw, i, box) for i, (_, box) in enumerate(prepared)]

    def _postprocess(self, raw: list[torch.Tensor], i: int, box: Letterbox) -> Detections:
        rows = decode_outputs([r[i : i + 1].float().cpu() for r in raw], self.anchors, self.strides)[
            0
        ]  # [N, 6]
        rows = suppress(
            rows,
            min_score=self.conf_threshold,
            max_candidates=MAX_CANDIDATES,
            iou_threshold=self.nms_threshold,
            merge=self.box_merge,
            radial=box if self.radial_angles else None,
        )
        boxes = box.to_original(rows[:, :5]).numpy().astype(np.float32, copy=False)
        return Detections(boxes=boxes, scores=rows[:, 5].numpy().astype(np.float32, copy=True))


def load_detector(
    weights: str | Path | None = None,
    variant: str | None = None,
    input_size: int | None = None,
    device: str = "cpu",
    backend: str = "torch",
    conf_threshold: float | None = None,
    nms_threshold: float | None = None,
    *,
    mask_disc: bool = False,
    box_merge: bool = True,
    radial_angles: bool = True,
    threads: int | None = None,
) -> Detector:
    """Load a detector from a weights file (``.pt`` from ``save_weights``, or an exported ``.onnx``).

    Args:
        weights: the file; ``None`` takes the shipped ``models/weights/default.pt``.
        variant: if given, the weights must be of this variant.
        input_size: square input side (a multiple of 32); ``None`` takes the weights' own.
        device: torch device (``cpu``, ``cuda``); backend: ``torch`` or ``onnxruntime``.
        conf_threshold, nms_threshold: override the weights' counting and ONMS thresholds.
        mask_disc: black out everything outside the frame's inscribed circle (the fisheye disc).
        box_merge: refit each kept box to the candidates ONMS suppressed for it (``models.box_merge``).
        radial_angles: boxes away from the disc centre take the radial angle (``Detector``).
        threads: set torch's intra-op thread count (once, process-wide).

    Raises:
        WeightsError: no such file, a corrupt file, a file of another variant.
    """
    if threads is not None:
        torch.set_num_threads(threads)
    path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
    if weights is None and not path.is_file():
        raise WeightsError(
            f"no bundled weights at {path}; train with `occupancy train` and save to that path, "
            "or pass a weights file"
        )
    if path.suffix == ".onnx":
        backend_, meta, size = _load_onnx(path, variant, input_size, device, backend)
    else:
        backend_, meta, size = _load_torch(path, variant, input_size, device, backend)
    return Detector(
        backend_,
        meta,
        input_size=size,
        conf_threshold=meta.conf_threshold if conf_threshold is None else conf_threshold,
        nms_threshold=meta.nms_threshold if nms_threshold is None else nms_threshold,
        mask_disc=mask_disc,
        box_merge=box_merge,
        radial_angles=radial_angles,
    )


def _load_torch(
    path: Path, variant: str | None, input_size: int | None, device: str, backend: str
) -> tuple[Backend, WeightsMeta, int]:
    """The backend running a ``.pt`` weights file, its metadata and the input size to run at."""
    state, meta = load_weights(path, expect_variant=variant)
    try:
        model = build_model(meta.variant, attention=meta.attention, input_size=meta.input_size)
        model.load_state_dict(state, strict=True)
    except (ValueError, RuntimeError) as err:
        raise WeightsError(
            f"{path}: does not fit variant {meta.variant!r}: {' '.join(str(err).split())[:200]}"
        ) from None
    size = input_size or meta.input_size
    return make_backend(backend, model, size, device), meta, size


def _load_onnx(
    path: Path, variant: str | None, input_size: int | None, device: str, backend: str
) -> tuple[Backend, WeightsMeta, int]:
    """The ONNX Runtime backend running an exported file, its metadata and its input size."""
    from models.backends.onnxruntime_backend import OnnxRuntimeBackend
    from models.export import onnx_input_size, read_onnx_meta

    if backend != "onnxruntime":
        raise WeightsError(f"{path}: an ONNX file runs with backend='onnxruntime', not {backend!r}")
    if not path.is_file():
        raise WeightsError(f"{path}: no such weights file")
    meta = read_onnx_meta(path)
    if variant is not None and meta.variant != variant:
        raise WeightsError(f"{path}: weights are for variant {meta.variant!r}, not {variant!r}")
    size = onnx_input_size(path)
    if input_size is not None and input_size != size:
        raise WeightsError(f"{path}: exported for input size {size}, not {input_size}; re-export it")
    return OnnxRuntimeBackend(path, device=device), meta, size
