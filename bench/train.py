"""``occupancy bench train``: seconds per training step (forward, loss, backward, SGD step).

Three settings of the same network in one process, each the median of ``--steps`` timed steps after
two warm-up steps: the baseline (NCHW tensors, every block trained), channels-last, and channels-last
with the backbone's first ``--freeze`` blocks fixed (``--freeze-blocks``). The batch is random images
with a few radial boxes each (the step's cost does not depend on the pixels), so no data is needed.
The ratios are the figures to compare; absolute times move with the machine's load.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

from bench.options import add_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--variant", default="sarm-mobilenetv2", help="network variant")
    parser.add_argument("--input-size", type=int, default=384, help="square input in pixels (default 384)")
    parser.add_argument("--batch", type=int, default=8, help="images per step (default 8)")
    parser.add_argument("--steps", type=int, default=5, help="timed steps per setting (median; default 5)")
    parser.add_argument(
        "--freeze", type=int, default=4, help="blocks frozen in the third setting (default 4)"
    )
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    add_json(parser, last_line=True)


def _batch(size: int, batch: int, seed: int = 0) -> tuple[Any, list[Any]]:
    """``([B, 3, S, S] images, B tensors [6, 5] of radial boxes)``, deterministic for ``seed``."""
    import math

    import torch

    from models.boxes import radial_angle

    g = torch.Generator().manual_seed(seed)
    images = torch.rand(batch, 3, size, size, generator=g)
    targets = []
    for _ in range(batch):
        r = size * (0.1 + 0.3 * torch.rand(6, generator=g))
        phi = 2 * math.pi * torch.rand(6, generator=g)
        cx, cy = size / 2 + r * torch.cos(phi), size / 2 + r * torch.sin(phi)
        w, h = size * 0.05 * torch.ones(6), size * 0.12 * torch.ones(6)
        targets.append(torch.stack([cx, cy, w, h, radial_angle(cx, cy, size / 2, size / 2)], 1))
    return images, targets


def run(args: argparse.Namespace) -> int:
    import torch

    from models.anchors import anchors_for
    from models.errors import UsageError
    from models.loss import RotatedYoloLoss
    from models.net import VARIANTS, build_model

    if args.variant not in VARIANTS:
        raise UsageError(f"--variant: unknown {args.variant!r}; expected one of {', '.join(VARIANTS)}")
    if args.input_size < 64 or args.input_size % 32 or args.batch < 1 or args.steps < 1 or args.freeze < 0:
        raise UsageError(
            "--input-size must be a multiple of 32 (>= 64), --batch and --steps >= 1, --freeze >= 0"
        )
    if args.threads is not None:
        if args.threads < 1:
            raise UsageError(f"--threads: must be at least 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    images, targets = _batch(args.input_size, args.batch)

    def step_seconds(channels_last: bool, freeze: int) -> float:
        torch.manual_seed(0)
        model = build_model(args.variant, anchors=anchors_for(args.input_size), input_size=args.input_size)
        try:
            model.freeze_leading_blocks(freeze)
        except ValueError as err:
            raise UsageError(f"--freeze: {err}") from None
        fmt = torch.channels_last if channels_last else torch.contiguous_format
        model = model.to(memory_format=fmt).train()  # type: ignore[call-overload]
        criterion = RotatedYoloLoss(model.anchors, model.strides)
        optimizer = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=1e-4, momentum=0.9)
        x = images.contiguous(memory_format=fmt)
        times = []
        for i in range(args.steps + 2):
            start = time.perf_counter()
            loss, _ = criterion(model(x), targets)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if i >= 2:
                times.append(time.perf_counter() - start)
        return statistics.median(times)

    settings = {
        "baseline (NCHW, all blocks trained)": (False, 0),
        "channels-last": (True, 0),
        f"channels-last, {args.freeze} blocks frozen": (True, args.freeze),
    }
    seconds = {name: step_seconds(*setting) for name, setting in settings.items()}
    base = next(iter(seconds.values()))
    print(
        f"training step of {args.variant} at {args.input_size}, batch {args.batch}, "
        f"{torch.get_num_threads()} threads, median of {args.steps} steps"
    )
    print(f"  {'setting':40s} {'s/step':>8s} {'images/s':>9s} {'speed-up':>9s}")
    for name, s in seconds.items():
        print(f"  {name:40s} {s:8.3f} {args.batch / s:9.2f} {base / s:8.2f}x")
    if args.json:
        doc = {
            "variant": args.variant,
            "input_size": args.input_size,
            "batch": args.batch,
            "threads": torch.get_num_threads(),
            "seconds_per_step": seconds,
            "speedup": {name: base / s for name, s in seconds.items()},
        }
        print(json.dumps(doc))
    return 0
