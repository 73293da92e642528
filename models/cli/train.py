"""``occupancy train``: train the SARM rotated-YOLO on CEPDOF/HABBOF/MW-R-format or rendered data.

Writes checkpoints (``last.pt``, resumable with ``--resume``), ``metrics.csv``, ``steps.csv``,
``curves.png``, ``best.pt`` and, at the end, ``weights.pt`` with full metadata into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

from models.errors import UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        nargs="+",
        required=True,
        metavar="DIR_OR_JSON",
        help="training datasets (COCO-style JSON, a folder with annotations.json, or a HABBOF folder)",
    )
    parser.add_argument("--val", required=True, metavar="DIR_OR_JSON", help="validation dataset")
    parser.add_argument(
        "--val-limit",
        type=int,
        default=None,
        metavar="N",
        help="validate on the first N frames of --val only (default: all)",
    )
    parser.add_argument(
        "--variant", default="sarm-mobilenetv2", help="network variant (default sarm-mobilenetv2)"
    )
    parser.add_argument("--attention", default="sarm", help="sarm | cbam | se | none (default sarm)")
    parser.add_argument(
        "--input-size", type=int, default=416, help="square input in pixels, a multiple of 32"
    )
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--lr", type=float, default=1e-3, help="peak learning rate (after warm-up)")
    parser.add_argument("--lr-floor", type=float, default=0.05, help="final lr as a fraction of --lr")
    parser.add_argument("--optimizer", default="sgd", choices=["sgd", "adamw"])
    parser.add_argument("--momentum", type=float, default=0.9)
    parser.add_argument("--weight-decay", type=float, default=5e-4)
    parser.add_argument("--warmup-steps", type=int, default=200)
    parser.add_argument("--ema", type=float, default=0.999, help="weights moving-average decay (0: off)")
    parser.add_argument(
        "--pretrained",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="ImageNet-initialised backbone where the variant has one (default on)",
    )
    parser.add_argument(
        "--init",
        default=None,
        metavar="WEIGHTS",
        help="fine-tune: start from this weights file (same variant and attention; any input size)",
    )
    parser.add_argument(
        "--freeze-blocks",
        type=int,
        default=0,
        metavar="N",
        help="keep the backbone's first N blocks fixed (4 covers MobileNetV2's strides 2 and 4; "
        "default 0: train all)",
    )
    parser.add_argument(
        "--channels-last",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="NHWC tensors while training (faster on CPUs; default on)",
    )
    parser.add_argument("--augment", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--low-light", type=float, default=0.25, help="probability of low-light simulation")
    parser.add_argument("--nms-iou", type=float, default=0.45, help="ONMS rotated-IoU threshold")
    parser.add_argument(
        "--anchor-ratio",
        type=float,
        default=None,
        metavar="R",
        help="every anchor whose sides are within R times a person's is a positive for it (YOLOv5 uses "
        "4; default: the thesis's one best anchor)",
    )
    parser.add_argument(
        "--conf-target",
        choices=("one", "iou"),
        default="one",
        help="a positive's confidence target: 1 (the thesis) or the rotated IoU of its box (IoU-aware)",
    )
    parser.add_argument("--out", default="runs/train", metavar="RUN_DIR")
    parser.add_argument("--resume", default=None, metavar="CKPT", help="continue from a checkpoint (last.pt)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N")
    parser.add_argument("--workers", type=int, default=0, help="data-loading worker processes")
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: torch's choice; 1 is fastest on a crowded CPU)",
    )
    parser.add_argument(
        "--max-minutes",
        type=float,
        default=None,
        help="time budget of the whole run (resumes included): the lr schedule anneals by then, "
        "and the run stops (after validating and saving) when it is spent; a run with no "
        "weights yet trains at least one batch",
    )
    parser.add_argument("--cache-mb", type=int, default=2048, help="memory for decoded training frames")
    parser.add_argument("--log-every", type=int, default=10, help="steps per row of steps.csv")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")


def _check(args: argparse.Namespace) -> None:
    from models.net import ATTENTIONS, VARIANTS

    if args.variant not in VARIANTS:
        raise UsageError(
            f"--variant: unknown variant {args.variant!r}; expected one of {', '.join(VARIANTS)}"
        )
    if args.attention not in ATTENTIONS:
        raise UsageError(f"--attention: unknown {args.attention!r}; expected one of {', '.join(ATTENTIONS)}")
    if args.input_size < 64 or args.input_size % 32:
        raise UsageError(f"--input-size: must be a multiple of 32 and at least 64, got {args.input_size}")
    positive = {"--batch": args.batch, "--epochs": args.epochs, "--log-every": args.log_every}
    for flag, value in positive.items():
        if value < 1:
            raise UsageError(f"{flag}: must be at least 1, got {value}")
    if not args.lr > 0:
        raise UsageError(f"--lr: must be positive, got {args.lr}")
    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads: must be at least 1, got {args.threads}")
    if args.weight_decay < 0 or args.warmup_steps < 0 or args.workers < 0 or args.cache_mb < 0:
        raise UsageError("--weight-decay, --warmup-steps, --workers and --cache-mb must not be negative")
    if not 0 <= args.momentum < 1 or not 0 <= args.ema < 1 or not 0 <= args.low_light <= 1:
        raise UsageError("--momentum and --ema must be in [0, 1), --low-light in [0, 1]")
    if args.max_minutes is not None and not args.max_minutes > 0:
        raise UsageError(f"--max-minutes: must be positive, got {args.max_minutes}")
    if args.val_limit is not None and args.val_limit < 1:
        raise UsageError(f"--val-limit: must be at least 1, got {args.val_limit}")
    for path in [*args.data, args.val]:
        if not Path(path).exists():
            raise UsageError(f"{path}: no such dataset file or folder")
    if args.anchor_ratio is not None and not args.anchor_ratio > 1:
        raise UsageError(f"--anchor-ratio: must be over 1, got {args.anchor_ratio}")
    if args.freeze_blocks < 0:
        raise UsageError(f"--freeze-blocks: must not be negative, got {args.freeze_blocks}")
    if args.init is not None and not Path(args.init).is_file():
        raise UsageError(f"--init: {args.init}: no such weights file")
    if args.resume is not None and not Path(args.resume).is_file():
        raise UsageError(f"--resume: {args.resume}: no such checkpoint file")
    if args.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise UsageError(f"--device {args.device}: CUDA is not available on this machine")
    elif args.device != "cpu":
        raise UsageError(f"--device: expected cpu or cuda[:N], got {args.device!r}")


def command_line(args: argparse.Namespace) -> str:
    """The ``occupancy train`` command that reproduces this run, every setting spelled out."""
    words = ["occupancy", "train", "--data", *map(str, args.data), "--val", str(args.val)]
    for flag in [
        "val_limit",
        "variant",
        "attention",
        "input_size",
        "batch",
        "epochs",
        "lr",
        "lr_floor",
        "optimizer",
        "momentum",
        "weight_decay",
        "warmup_steps",
        "ema",
        "init",
        "freeze_blocks",
        "low_light",
        "nms_iou",
        "anchor_ratio",
        "conf_target",
        "out",
        "seed",
        "device",
        "workers",
        "threads",
        "max_minutes",
    ]:
        value = getattr(args, flag)
        if value is not None:
            words += [f"--{flag.replace('_', '-')}", str(value)]
    words.append("--pretrained" if args.pretrained else "--no-pretrained")
    words.append("--augment" if args.augment else "--no-augment")
    words.append("--channels-last" if args.channels_last else "--no-channels-last")
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    _check(args)
    from models.train import TrainConfig, train

    cfg = TrainConfig(
        data=[str(p) for p in args.data],
        val=str(args.val),
        out=str(args.out),
        variant=args.variant,
        attention=args.attention,
        input_size=args.input_size,
        batch=args.batch,
        epochs=args.epochs,
        lr=args.lr,
        optimizer=args.optimizer,
        momentum=args.momentum,
        weight_decay=args.weight_decay,
        warmup_steps=args.warmup_steps,
        lr_floor=args.lr_floor,
        pretrained=args.pretrained,
        init=args.init,
        freeze_blocks=args.freeze_blocks,
        channels_last=args.channels_last,
        ema=args.ema,
        augment=args.augment,
        low_light=args.low_light,
        nms_iou=args.nms_iou,
        anchor_ratio=args.anchor_ratio,
        conf_target=args.conf_target,
        val_limit=args.val_limit,
        seed=args.seed,
        device=args.device,
        workers=args.workers,
        max_minutes=args.max_minutes,
        threads=args.threads,
        log_every=args.log_every,
        cache_mb=args.cache_mb,
        command=command_line(args),
    )
    result = train(cfg, resume=args.resume, progress=not args.no_progress)
    summary = {
        "weights": str(result.weights),
        "epochs": result.epochs_done,
        "best_epoch": result.best_epoch,
        "val_ap50": result.best_ap50,
        "conf": result.conf,
        "train_seconds": round(result.elapsed_s, 1),
        **result.metrics,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"wrote {result.weights} (best epoch {result.best_epoch}/{result.epochs_done}: val AP50 "
            f"{result.best_ap50:.4f}, counting threshold {result.conf:.3f}, "
            f"{result.elapsed_s / 60:.1f} min)"
        )
    return 0
