"""``occupancy export --format onnx|torchscript``: the raw network for other runtimes.

The exported graph takes ``images [B, 3, S, S]`` float32 RGB in [0, 1] and gives the three raw
levels; the weights' metadata (variant, thresholds, anchors ...) is embedded, so
``occupancy detect --weights model.onnx`` and ``load_detector("model.onnx", backend="onnxruntime")``
decode and count exactly as with the ``.pt`` file.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--format", required=True, choices=("onnx", "torchscript"), help="export format")
    parser.add_argument("--weights", help="weights file (.pt); default: the bundled weights")
    parser.add_argument(
        "--out", metavar="FILE", help="output file; default: <weights stem>.onnx or .torchscript.pt"
    )
    parser.add_argument(
        "--input-size", type=int, help="input size baked into the export; default: the weights'"
    )


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from models.detector import DEFAULT_WEIGHTS
    from models.errors import UsageError, WeightsError
    from models.export import export_model
    from models.net import build_model
    from models.weights import load_weights

    if args.input_size is not None and (args.input_size <= 0 or args.input_size % 32):
        raise UsageError(f"--input-size must be a positive multiple of 32, got {args.input_size}")
    weights = Path(args.weights) if args.weights else DEFAULT_WEIGHTS
    if args.weights is None and not weights.is_file():
        raise WeightsError(f"no bundled weights at {weights}; train with `occupancy train` or pass --weights")
    state, meta = load_weights(weights)
    model = build_model(meta.variant, attention=meta.attention, input_size=meta.input_size)
    model.load_state_dict(state)
    size = args.input_size or meta.input_size
    meta = replace(meta, input_size=size)
    suffix = ".onnx" if args.format == "onnx" else ".torchscript.pt"
    out = Path(args.out) if args.out else Path(weights.stem + suffix)
    export_model(model, out, args.format, size, meta=meta)
    print(f"wrote {out} ({args.format}, {meta.variant}, input {size})")
    return 0
