"""``occupancy bench detector``: whole ``detect()`` latency against a RAPiD-size reference network.

Measured in one process, interleaved run by run so that both see the same machine load:

* ``detect``: the chosen variant's whole ``Detector.detect()`` on a 2048x2048 frame (letterbox,
  forward, decode, threshold, ONMS, box merging, mapping back), with the given weights or random-init
  weights; ``detect_no_merge`` the same without box merging (``models.box_merge``), and the boxes
  kept on that frame;
* ``forward``: the variant's network forward pass alone at the same input size (same backend);
* ``teacher`` (``--teacher``): the COCO rotate-and-detect teacher's whole ``detect()`` on the same
  frame (``models.teacher``), the baseline the SARM model must beat on speed;
* ``reference``: a plain Darknet-53 YOLOv3 with 3 anchors x 6 outputs per level (61.5M parameters,
  the RAPiD size class, written here independently of ``models.net``) forward pass at 608, eager
  PyTorch in inference mode.

Figures are medians over ``--runs`` runs after two warm-up runs; ``ratio`` is reference / detect
(and teacher / detect).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

from bench.options import add_json, add_runs

REAL_FRAME = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "Lunch2_000001.jpg"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--variant", default="sarm-mobilenetv2", help="network variant (models.net.VARIANTS)")
    parser.add_argument("--attention", default="sarm", help="attention module")
    parser.add_argument("--input-size", type=int, default=608, help="network input size")
    parser.add_argument("--backend", choices=("torch", "onnxruntime"), default="torch")
    parser.add_argument("--weights", help="weights file; default: random-init weights (fine for timing)")
    add_runs(parser, 10, "timed runs (median reported)")
    parser.add_argument("--threads", type=int, default=2, help="torch/ONNX Runtime intra-op threads")
    parser.add_argument("--no-reference", action="store_true", help="skip the reference network")
    parser.add_argument("--teacher", action="store_true", help="also time the COCO rotate-and-detect teacher")
    add_json(parser)


def _reference_network() -> Any:
    """Darknet-53 + YOLOv3 neck and heads, 3 anchors x 6 outputs per level (RAPiD's size)."""
    import torch
    from torch import nn

    def cbl(c_in: int, c_out: int, k: int, s: int = 1) -> nn.Sequential:
        return nn.Sequential(
            nn.Conv2d(c_in, c_out, k, s, k // 2, bias=False), nn.BatchNorm2d(c_out), nn.LeakyReLU(0.1)
        )

    class Res(nn.Module):
        def __init__(self, c: int) -> None:
            super().__init__()
            self.body = nn.Sequential(cbl(c, c // 2, 1), cbl(c // 2, c, 3))

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return x + self.body(x)

    def stage(c_in: int, c: int, n: int) -> nn.Sequential:
        return nn.Sequential(cbl(c_in, c, 3, 2), *[Res(c) for _ in range(n)])

    def five(c_in: int, c: int) -> nn.Sequential:
        return nn.Sequential(
            cbl(c_in, c, 1), cbl(c, 2 * c, 3), cbl(2 * c, c, 1), cbl(c, 2 * c, 3), cbl(2 * c, c, 1)
        )

    class YoloV3(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.s12 = nn.Sequential(cbl(3, 32, 3), stage(32, 64, 1), stage(64, 128, 2))
            self.s3, self.s4, self.s5 = stage(128, 256, 8), stage(256, 512, 8), stage(512, 1024, 4)
            self.f5, self.f4, self.f3 = five(1024, 512), five(768, 256), five(384, 128)
            self.l5, self.l4 = cbl(512, 256, 1), cbl(256, 128, 1)
            self.h5 = nn.Sequential(cbl(512, 1024, 3), nn.Conv2d(1024, 18, 1))
            self.h4 = nn.Sequential(cbl(256, 512, 3), nn.Conv2d(512, 18, 1))
            self.h3 = nn.Sequential(cbl(128, 256, 3), nn.Conv2d(256, 18, 1))
            self.up = nn.Upsample(scale_factor=2.0, mode="nearest")

        def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
            c3 = self.s3(self.s12(x))
            c4 = self.s4(c3)
            x5 = self.f5(self.s5(c4))
            x4 = self.f4(torch.cat([self.up(self.l5(x5)), c4], 1))
            x3 = self.f3(torch.cat([self.up(self.l4(x4)), c3], 1))
            return [self.h3(x3), self.h4(x4), self.h5(x5)]

    return YoloV3().eval()


def _frame() -> Any:
    import cv2
    import numpy as np

    image = cv2.imread(str(REAL_FRAME)) if REAL_FRAME.is_file() else None
    if image is None or image.shape[:2] != (2048, 2048):
        image = np.random.default_rng(0).integers(0, 256, (2048, 2048, 3), dtype=np.uint8)
    return image


def measure(args: argparse.Namespace) -> dict[str, Any]:
    import torch

    from models.detector import Detector, load_detector
    from models.net import build_model

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.weights:
        detector = load_detector(args.weights, input_size=args.input_size, backend=args.backend)
        variant = detector.meta.variant
    else:
        model = build_model(args.variant, attention=args.attention).eval()
        detector = Detector.from_model(model, input_size=args.input_size, backend=args.backend)
        variant = args.variant
    frame = _frame()
    size = detector.input_size
    x = torch.rand(1, 3, size, size)
    reference: Any = None if args.no_reference else _reference_network()
    teacher: Any = None
    if args.teacher:
        from models.teacher import load_teacher

        teacher = load_teacher(threads=args.threads)
    x_ref = torch.rand(1, 3, 608, 608)

    def timed(fn: Any) -> float:
        start = time.perf_counter()
        fn()
        return time.perf_counter() - start

    def ref_forward() -> None:
        with torch.inference_mode():
            reference(x_ref)

    def detect_plain() -> None:
        detector.box_merge = False
        try:
            detector.detect(frame)
        finally:
            detector.box_merge = True

    detect_s, plain_s, forward_s, ref_s, teacher_s = [], [], [], [], []
    for i in range(args.runs + 2):
        d = timed(lambda: detector.detect(frame))
        p = timed(detect_plain)
        f = timed(lambda: detector.backend(x))
        r = timed(ref_forward) if reference is not None else float("nan")
        t = timed(lambda: teacher.detect(frame)) if teacher is not None else float("nan")
        if i >= 2:
            detect_s.append(d)
            plain_s.append(p)
            forward_s.append(f)
            ref_s.append(r)
            teacher_s.append(t)
    result: dict[str, Any] = {
        "variant": variant,
        "backend": args.backend,
        "input_size": size,
        "frame": f"{frame.shape[1]}x{frame.shape[0]}",
        "threads": args.threads,
        "runs": args.runs,
        "parameters": sum(p.numel() for p in build_model(variant).parameters()),
        "detect_ms": 1e3 * statistics.median(detect_s),
        "detect_no_merge_ms": 1e3 * statistics.median(plain_s),
        "boxes": len(detector.detect(frame)),
        "forward_ms": 1e3 * statistics.median(forward_s),
    }
    if teacher is not None:
        teacher_ms = 1e3 * statistics.median(teacher_s)
        result.update(
            teacher_detect_ms=teacher_ms,
            teacher_boxes=len(teacher.detect(frame)),
            speedup_detect_vs_teacher=teacher_ms / result["detect_ms"],
        )
    if reference is not None:
        ref_ms = 1e3 * statistics.median(ref_s)
        result.update(
            reference_parameters=sum(p.numel() for p in reference.parameters()),
            reference_forward_ms=ref_ms,
            speedup_detect_vs_reference=ref_ms / result["detect_ms"],
            speedup_forward_vs_reference=ref_ms / result["forward_ms"],
        )
    return result


def run(args: argparse.Namespace) -> int:
    from models.errors import UsageError

    if args.runs < 1:
        raise UsageError(f"--runs must be at least 1, got {args.runs}")
    if args.input_size <= 0 or args.input_size % 32:
        raise UsageError(f"--input-size must be a positive multiple of 32, got {args.input_size}")
    result = measure(args)
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"{result['variant']} ({result['parameters'] / 1e6:.2f}M params), backend {result['backend']}, "
        f"input {result['input_size']}, {result['frame']} frame, {result['threads']} threads, "
        f"median of {result['runs']}"
    )
    print(f"  whole detect():        {result['detect_ms']:8.1f} ms ({result['boxes']} boxes)")
    print(f"  without box merging:   {result['detect_no_merge_ms']:8.1f} ms")
    print(f"  forward only:          {result['forward_ms']:8.1f} ms")
    if "teacher_detect_ms" in result:
        print(
            f"  teacher detect():      {result['teacher_detect_ms']:8.1f} ms ({result['teacher_boxes']} boxes)"
        )
        print(f"  teacher / detect():    {result['speedup_detect_vs_teacher']:8.2f}x")
    if "reference_forward_ms" in result:
        print(
            f"  reference forward 608: {result['reference_forward_ms']:8.1f} ms "
            f"(Darknet-53 YOLOv3, {result['reference_parameters'] / 1e6:.1f}M params)"
        )
        print(f"  reference / detect():  {result['speedup_detect_vs_reference']:8.2f}x")
        print(f"  reference / forward:   {result['speedup_forward_vs_reference']:8.2f}x")
    return 0
