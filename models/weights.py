"""The weights file: a torch file holding the state dict and the metadata needed to reproduce counts.

Layout (a dict saved with ``torch.save``, read with ``torch.load(weights_only=True)``)::

    {"format": "fisheye-occupancy-weights", "meta": {...WeightsMeta fields...}, "state_dict": {...}}

Floating-point tensors are stored as float16 by default (half the size; the shipped file stays well
under 30 MB) and come back as float32. ``meta.sha256`` is the checksum of the stored tensors, checked on
every load, so a damaged file is refused rather than silently giving other counts.
"""

from __future__ import annotations

import datetime as dt
import hashlib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import torch
from torch import nn

from models.errors import WeightsError
from models.files import atomic_write

FORMAT = "fisheye-occupancy-weights"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class WeightsMeta:
    """Metadata that travels with the weights.

    Attributes:
        variant, attention: ``models.net.build_model`` arguments that rebuild the network.
        input_size: the input size (pixels, square) it was trained and validated at.
        anchors: ``[3][A][2]`` anchor ``(w, h)`` in input pixels; strides: ``[8, 16, 32]``.
        conf_threshold: the counting threshold (a box counts when its score is at least this).
        nms_threshold: the ONMS rotated-IoU threshold.
        recipe: how it was made (command line, config, data sets, epochs, seed ...).
        metrics: validation figures (``ap50``, ``ap`` ...).
        created: ISO 8601 UTC time of saving; sha256: checksum of the stored state (set on save).
    """

    variant: str
    attention: str
    input_size: int
    anchors: list[list[list[float]]]
    strides: list[int]
    conf_threshold: float = 0.3
    nms_threshold: float = 0.45
    recipe: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    created: str = ""
    sha256: str = ""
    format_version: int = FORMAT_VERSION

    @staticmethod
    def for_model(model: nn.Module, **kwargs: Any) -> WeightsMeta:
        """Metadata describing ``model`` (a ``RotatedYolo``); ``kwargs`` set the other fields."""
        return WeightsMeta(
            variant=str(model.variant),
            attention=str(model.attention),
            input_size=int(kwargs.pop("input_size", model.input_size)),
            anchors=model.anchors.tolist(),  # type: ignore[operator]
            strides=[int(s) for s in model.strides],  # type: ignore[union-attr]
            **kwargs,
        )

    @staticmethod
    def from_dict(source: str, data: Any) -> WeightsMeta:
        """Parse and check the ``meta`` dict of a weights file named ``source``."""
        if not isinstance(data, dict):
            raise WeightsError(f"{source}: missing metadata")
        known = {f.name for f in fields(WeightsMeta)}
        required = {"variant", "attention", "input_size", "anchors", "strides", "sha256"}
        missing = sorted(required - data.keys())
        if missing:
            raise WeightsError(f"{source}: metadata lacks {', '.join(missing)}")
        if int(data.get("format_version", 0)) > FORMAT_VERSION:
            raise WeightsError(
                f"{source}: weights format version {data['format_version']} is newer than this "
                f"software reads ({FORMAT_VERSION})"
            )
        try:
            return WeightsMeta(**{k: v for k, v in data.items() if k in known})
        except TypeError as err:
            raise WeightsError(f"{source}: bad metadata: {err}") from None


def state_checksum(state: dict[str, torch.Tensor]) -> str:
    """sha256 over the state's names, dtypes, shapes and bytes, in sorted name order."""
    digest = hashlib.sha256()
    for name in sorted(state):
        tensor = state[name].detach().cpu().contiguous()
        digest.update(f"{name}|{tensor.dtype}|{list(tensor.shape)}|".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def save_weights(path: str | Path, model: nn.Module, meta: WeightsMeta, *, half: bool = True) -> WeightsMeta:
    """Write ``model``'s state and ``meta`` to ``path`` atomically (temporary file, then rename).

    ``half`` stores floating-point tensors as float16. Returns the metadata as written (with
    ``created`` and ``sha256`` filled in).
    """
    path = Path(path)
    state = {
        k: (
            v.detach().to("cpu", torch.float16 if half else torch.float32)
            if v.is_floating_point()
            else v.cpu()
        )
        for k, v in model.state_dict().items()
    }
    created = meta.created or dt.datetime.now(dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    meta = replace(meta, created=created, sha256=state_checksum(state))
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "meta": asdict(meta), "state_dict": state}
    atomic_write(path, lambda fh: torch.save(doc, fh), binary=True)
    return meta


def load_weights(
    path: str | Path, *, expect_variant: str | None = None
) -> tuple[dict[str, torch.Tensor], WeightsMeta]:
    """Read a weights file: ``(state_dict with float32 tensors, WeightsMeta)``.

    Raises:
        WeightsError: not a file; not a torch file or corrupt; no metadata; checksum mismatch; a
            variant other than ``expect_variant``. The message is one line naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{path}: no such weights file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # pickle/zip/EOF/runtime errors all mean "not a usable torch file"
        reason = " ".join(str(err).split())[:200] or type(err).__name__
        raise WeightsError(
            f"{path}: not a readable weights file (corrupt or not a torch file): {reason}"
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT or "meta" not in blob:
        raise WeightsError(f"{path}: missing metadata (not a fisheye-occupancy weights file)")
    meta = WeightsMeta.from_dict(str(path), blob["meta"])
    state = blob.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise WeightsError(f"{path}: no state dict")
    if state_checksum(state) != meta.sha256:
        raise WeightsError(f"{path}: checksum mismatch (the file is damaged or was edited)")
    if expect_variant is not None and meta.variant != expect_variant:
        raise WeightsError(f"{path}: weights are for variant {meta.variant!r}, not {expect_variant!r}")
    return {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}, meta
