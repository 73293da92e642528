"""Training checkpoints: everything needed to continue a run exactly where it stopped.

A checkpoint is a dict saved with ``torch.save`` (written atomically)::

    {"kind": "fisheye-occupancy-checkpoint", "epoch": completed epochs, "step": optimiser steps,
     "model": state dict, "ema": state dict or None, "optimizer": ..., "scheduler": ...,
     "rng": {"python", "numpy", "torch", "cuda"}, "config": TrainConfig as a dict,
     "best": {"ap50", "epoch", "conf"}, "elapsed_s": training seconds so far}
"""

from __future__ import annotations

import os
import random
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from models.errors import DataError

KIND = "fisheye-occupancy-checkpoint"


def rng_state() -> dict[str, Any]:
    """The global random states of Python, NumPy and torch (CPU and CUDA)."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
    }


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if state.get("cuda") is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    """Write ``payload`` (see the module docstring; ``kind`` is added) atomically to ``path``."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save({"kind": KIND, **payload}, fh)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint written by ``save_checkpoint``; ``DataError`` if it is not one."""
    source = Path(path)
    if not source.is_file():
        raise DataError(str(source), "", "no such checkpoint file")
    try:
        # Our own file: it holds RNG states (tuples, numpy arrays), so the full unpickler is needed.
        blob = torch.load(source, map_location="cpu", weights_only=False)
    except Exception as err:
        raise DataError(str(source), "", f"not a readable checkpoint ({type(err).__name__})") from None
    if not isinstance(blob, dict) or blob.get("kind") != KIND:
        raise DataError(str(source), "", "not a fisheye-occupancy training checkpoint")
    return blob
