"""The training loop of the SARM rotated-YOLO (``occupancy train``).

One run writes into ``out/``:

* ``last.pt`` - checkpoint after every epoch (``models.train.checkpoint``), to resume from;
* ``best.pt`` - weights file (``models.weights``) of the epoch with the best validation AP50;
* ``metrics.csv`` (one row per epoch), ``steps.csv`` (loss parts every ``log_every`` steps) and
  ``curves.png`` (the training curves);
* ``weights.pt`` - at the end: the best epoch's weights with full metadata (variant, input size,
  the count-MAE-minimising counting threshold, ONMS threshold, recipe, metrics, training time).

SGD with momentum and weight decay (thesis section 3.5.2), a linear warm-up then cosine decay per
step, and an exponential moving average of the weights (what is validated and shipped). Randomness is
fixed by ``seed``: the data order and each sample's augmentation are functions of ``(seed, epoch,
index)``, and the global RNG states are saved in the checkpoint, so a resumed run continues exactly.
"""

from __future__ import annotations

import copy
import logging
import math
import random
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from models.anchors import anchors_for
from models.data.augment import AugmentConfig
from models.data.dataset import TrainingSet, make_loader
from models.errors import DataError
from models.eval.evaluate import COUNT_KEYS, QUALITY_KEYS
from models.loss import RotatedYoloLoss
from models.net import build_model
from models.train.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from models.train.metrics import EPOCH_COLUMNS, LOSS_PARTS, STEP_COLUMNS, CsvLog, plot_curves, read_csv
from models.train.schedule import TimeBudget, warmup_cosine
from models.train.validate import Validation, ValidationSet, validate
from models.weights import WeightsMeta, save_weights

log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    """Everything that defines a run (stored in checkpoints and in the weights' recipe)."""

    data: list[str]
    val: str
    out: str = "runs/train"
    variant: str = "sarm-mobilenetv2"
    attention: str = "sarm"
    input_size: int = 416
    batch: int = 8
    epochs: int = 10
    lr: float = 1e-3
    optimizer: str = "sgd"
    momentum: float = 0.9
    weight_decay: float = 5e-4
    warmup_steps: int = 200
    lr_floor: float = 0.05
    pretrained: bool = True
    init: str | None = None
    """Start from this weights file's parameters (fine-tuning; same variant and attention)."""
    freeze_blocks: int = 0
    """Backbone blocks kept fixed from the input side (``RotatedYolo.freeze_leading_blocks``)."""
    channels_last: bool = True
    """NHWC tensors in training (about 1.4x faster steps for MobileNetV2 on a CPU)."""
    ema: float = 0.999
    """Decay of the weights' moving average (0 disables it)."""
    augment: bool = True
    low_light: float = 0.25
    nms_iou: float = 0.45
    anchor_ratio: float | None = None
    """``RotatedYoloLoss(anchor_ratio=)``: several positive anchors per person (None: the thesis's one)."""
    conf_target: str = "one"
    """``RotatedYoloLoss(conf_target=)``: ``"one"`` (the thesis) or ``"iou"`` (IoU-aware scores)."""
    val_limit: int | None = None
    """Validate on the first this many frames of ``val`` (all when None)."""
    val_every: int = 1
    """Validate every this many epochs (and always at the last one, the deadline or ``stop_after``):
    on a camera's 40 frames an epoch trains in seconds and validating each would cost a sixth."""
    until_ap50: float | None = None
    until_count_mae: float | None = None
    """Stop early once ``until_passes`` validations in a row reach AP50 >= ``until_ap50`` and count MAE
    <= ``until_count_mae`` (either None: that bound is not checked; both None: no early stop). Such an
    epoch is preferred over any that misses them when choosing the best weights."""
    until_passes: int = 2
    seed: int = 0
    device: str = "cpu"
    workers: int = 0
    threads: int | None = None
    """torch intra-op threads (None: torch's default). On a crowded CPU, 1 is often fastest."""
    max_minutes: float | None = None
    log_every: int = 10
    grad_clip: float = 10.0
    cache_mb: int = 2048
    command: str = ""
    """The command line that started the run (recorded as the recipe)."""
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class TrainResult:
    """What a run produced."""

    out: Path
    weights: Path
    epochs_done: int
    best_epoch: int
    best_ap50: float
    conf: float
    metrics: dict[str, float]
    elapsed_s: float


class ModelEma:
    """Exponential moving average of a model's weights, ramped up over the first updates."""

    def __init__(self, model: nn.Module, decay: float, tau: float = 300.0) -> None:
        self.module = copy.deepcopy(model).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.decay, self.tau, self.updates = decay, tau, 0

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1.0 - math.exp(-self.updates / self.tau))
        own = self.module.state_dict()
        for name, value in model.state_dict().items():
            if value.dtype.is_floating_point:
                own[name].mul_(d).add_(value.detach(), alpha=1.0 - d)
            else:
                own[name].copy_(value)


def _load_init(model: nn.Module, cfg: TrainConfig) -> None:
    """Copy the parameters of the weights file ``cfg.init`` into ``model``, keeping its own anchors.

    Anchors are in input pixels and follow ``cfg.input_size``; the regressions are relative to them,
    so weights trained at one input size fine-tune at another.

    Raises:
        DataError: unreadable weights, or weights of another variant or attention.
    """
    from models.errors import WeightsError
    from models.weights import load_weights

    assert cfg.init is not None
    try:
        state, meta = load_weights(cfg.init, expect_variant=cfg.variant)
    except WeightsError as err:
        raise DataError(cfg.init, "", str(err)) from None
    if meta.attention != cfg.attention:
        raise DataError(cfg.init, "attention", f"weights use {meta.attention!r}, this run {cfg.attention!r}")
    state.pop("anchors", None)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing != ["anchors"] or unexpected:
        raise DataError(
            cfg.init, "", f"state does not fit {cfg.variant}: missing {missing}, extra {unexpected}"
        )


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    if torch.cuda.is_available():
        torch.cuda.manual_seed_all(seed)


def make_optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """SGD (or AdamW) with weight decay on convolution weights only, not on norms and biases."""
    decay: list[nn.Parameter] = []
    no_decay: list[nn.Parameter] = []
    for p in model.parameters():
        if p.requires_grad:
            (decay if p.ndim > 1 else no_decay).append(p)
    groups = [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=cfg.lr, momentum=cfg.momentum, nesterov=True)
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(groups, lr=cfg.lr)
    raise DataError("--optimizer", "", f"unknown optimizer {cfg.optimizer!r}; expected sgd or adamw")


VALIDATION_COLUMNS = ("val_ap", "val_ap50", "val_count_mae", "val_conf")
"""The metrics columns a validation fills (NaN in an epoch that was not validated)."""


def _validation_row(v: Validation) -> dict[str, Any]:
    return {
        "val_ap": v.result.ap if v.result.ap is not None else math.nan,
        "val_ap50": v.result.ap50 if v.result.ap50 is not None else math.nan,
        "val_count_mae": v.result.count_mae if v.result.count_mae is not None else math.nan,
        "val_conf": v.conf,
    }


def train(
    cfg: TrainConfig, *, resume: str | None = None, progress: bool = True, stop_after: int | None = None
) -> TrainResult:
    """Run (or resume) a training run; see the module docstring for what it writes.

    ``stop_after`` ends the run after that many epochs in total (the schedule still spans
    ``cfg.epochs``), as an interruption would; ``resume`` continues it.

    Raises:
        DataError: unreadable data, checkpoint, or a checkpoint of another variant/input size.
    """
    from tqdm import tqdm

    started = time.monotonic()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    device = torch.device(cfg.device)
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)

    aug = AugmentConfig(low_light=cfg.low_light) if cfg.augment else None
    train_set = TrainingSet(cfg.data, cfg.input_size, augment=aug, seed=cfg.seed, cache_mb=cfg.cache_mb)
    val_set = ValidationSet.load(cfg.val, cfg.input_size, cfg.val_limit)
    if len(train_set) < cfg.batch:
        raise DataError(
            ", ".join(cfg.data), "", f"{len(train_set)} frames, fewer than the batch size {cfg.batch}"
        )

    model = build_model(
        cfg.variant,
        attention=cfg.attention,
        pretrained_backbone=cfg.pretrained and cfg.init is None,  # --init overwrites it all
        anchors=anchors_for(cfg.input_size),
        input_size=cfg.input_size,
    )
    if cfg.init is not None:
        _load_init(model, cfg)
    try:
        model.freeze_leading_blocks(cfg.freeze_blocks)
    except ValueError as err:
        raise DataError("--freeze-blocks", "", str(err)) from None
    memory_format = torch.channels_last if cfg.channels_last else torch.contiguous_format
    model = model.to(device).to(memory_format=memory_format)  # type: ignore[call-overload]
    criterion = RotatedYoloLoss(
        model.anchors, model.strides, anchor_ratio=cfg.anchor_ratio, conf_target=cfg.conf_target
    ).to(device)
    optimizer = make_optimizer(model, cfg)
    steps_per_epoch = len(train_set) // cfg.batch
    budget = TimeBudget(cfg.max_minutes * 60.0 if cfg.max_minutes else None)
    scheduler = warmup_cosine(optimizer, steps_per_epoch * cfg.epochs, cfg.warmup_steps, cfg.lr_floor, budget)
    ema = ModelEma(model, cfg.ema) if cfg.ema > 0 else None

    epoch_log, step_log = CsvLog(out / "metrics.csv", EPOCH_COLUMNS), CsvLog(out / "steps.csv", STEP_COLUMNS)
    start_epoch, step, prior_s = 0, 0, 0.0
    best: dict[str, Any] = {"ap50": -1.0, "epoch": -1, "conf": 0.3, "metrics": {}}
    if resume is not None:
        ckpt = load_checkpoint(resume)
        old = ckpt.get("config", {})
        for key in ("variant", "attention", "input_size"):
            if old.get(key) != getattr(cfg, key):
                raise DataError(
                    resume, key, f"checkpoint has {old.get(key)!r}, this run {getattr(cfg, key)!r}"
                )
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        scheduler.load_state_dict(ckpt["scheduler"])
        if ema is not None and ckpt.get("ema") is not None:
            ema.module.load_state_dict(ckpt["ema"])
            ema.updates = int(ckpt.get("ema_updates", 0))
        set_rng_state(ckpt["rng"])
        start_epoch, step, prior_s = int(ckpt["epoch"]), int(ckpt["step"]), float(ckpt.get("elapsed_s", 0.0))
        best = ckpt.get("best", best)
        epoch_log.reset(ckpt.get("epoch_rows", []))
        step_log.reset(ckpt.get("step_rows", []))
    else:
        epoch_log.reset()
        step_log.reset()

    # --max-minutes is the whole run's budget, resumed parts included
    deadline = started + cfg.max_minutes * 60.0 - prior_s if cfg.max_minutes else None
    epoch_rows: list[dict[str, Any]] = list(read_csv(epoch_log.path))
    step_rows: list[dict[str, Any]] = list(read_csv(step_log.path))
    model.train()
    epochs_done = start_epoch
    passes = 0
    for epoch in range(start_epoch, cfg.epochs):
        # a run with no weights yet trains at least one batch and validates it, however little of the
        # budget the set-up left (a loaded machine must not turn a short budget into no weights)
        if deadline is not None and time.monotonic() >= deadline and best["epoch"] >= 0:
            break
        loader = make_loader(
            train_set, cfg.batch, shuffle=True, seed=cfg.seed, epoch=epoch, workers=cfg.workers
        )
        sums = dict.fromkeys(("loss", *LOSS_PARTS), 0.0)
        window = dict.fromkeys(("loss", *LOSS_PARTS), 0.0)
        n_batches = n_window = n_images = 0
        truncated = False
        t_epoch = time.monotonic()
        bar = tqdm(
            loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not progress, leave=False, mininterval=2.0
        )
        for images, targets in bar:
            images = images.to(device, non_blocking=True).contiguous(memory_format=memory_format)
            targets = [t.to(device) for t in targets]
            raw = model(images)
            loss, parts = criterion(raw, targets)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"loss became {float(loss)} at step {step} (lower --lr?)")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            optimizer.step()
            budget.used_s = prior_s + time.monotonic() - started
            scheduler.step()
            if ema is not None:
                ema.update(model)
            step += 1
            n_batches += 1
            n_window += 1
            n_images += len(images)
            values = {"loss": float(loss.detach()), **{k: parts[k] for k in LOSS_PARTS}}
            for k, v in values.items():
                sums[k] += v
                window[k] += v
            if n_window == cfg.log_every:
                row = {"epoch": epoch + 1, "step": step, "lr": optimizer.param_groups[0]["lr"]}
                row.update({k: v / n_window for k, v in window.items()})
                step_log.append(row)
                step_rows.append(row)
                window = dict.fromkeys(window, 0.0)
                n_window = 0
            bar.set_postfix(loss=f"{values['loss']:.2f}", pos=int(parts.get("n_pos", 0)), refresh=False)
            if deadline is not None and time.monotonic() >= deadline:
                truncated = True
                break
        bar.close()
        train_s = time.monotonic() - t_epoch
        epochs_done = epoch + 1
        last = (
            truncated
            or epochs_done >= cfg.epochs
            or (deadline is not None and time.monotonic() >= deadline)
            or (stop_after is not None and epochs_done >= stop_after)
        )
        trained = {
            "epoch": epochs_done,
            "step": step,
            "lr": optimizer.param_groups[0]["lr"],
            **{k: total / max(n_batches, 1) for k, total in sums.items()},
            "images_per_s": n_images / max(train_s, 1e-9),
        }
        if not last and epochs_done % max(cfg.val_every, 1) and best["epoch"] >= 0:
            elapsed = prior_s + time.monotonic() - started
            row = {**trained, "elapsed_s": round(elapsed, 1), **dict.fromkeys(VALIDATION_COLUMNS, math.nan)}
            epoch_rows.append({**row, "truncated": 0})
            epoch_log.append(epoch_rows[-1])
            continue
        eval_model = ema.module if ema is not None else model
        v = validate(eval_model, val_set, device=device, batch_size=cfg.batch, nms_iou=cfg.nms_iou)
        elapsed = prior_s + time.monotonic() - started
        row = {**trained, "elapsed_s": round(elapsed, 1), **_validation_row(v), "truncated": int(truncated)}
        epoch_log.append(row)
        epoch_rows.append(row)
        log.info(
            "epoch %d/%d: loss %.3f  val AP50 %.4f  AP %.4f  count MAE %.3f (conf %.3f)  %.2f img/s",
            epochs_done,
            cfg.epochs,
            row["loss"],
            row["val_ap50"],
            row["val_ap"],
            row["val_count_mae"],
            v.conf,
            row["images_per_s"],
        )
        reached = _reaches_target(v, cfg)
        passes = passes + 1 if reached else 0
        if (reached, v.ap50) > (bool(best.get("reached", False)), best["ap50"]):
            best = {
                "ap50": v.ap50,
                "epoch": epochs_done,
                "conf": v.conf,
                "metrics": _metrics(v),
                "reached": reached,
            }
            _write_weights(out / "best.pt", eval_model, cfg, best, elapsed)
        save_checkpoint(
            out / "last.pt",
            {
                "epoch": epochs_done,
                "step": step,
                "model": model.state_dict(),
                "ema": ema.module.state_dict() if ema is not None else None,
                "ema_updates": ema.updates if ema is not None else 0,
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "rng": rng_state(),
                "config": asdict(cfg),
                "best": best,
                "elapsed_s": elapsed,
                "epoch_rows": epoch_rows,
                "step_rows": step_rows,
            },
        )
        plot_curves(step_rows, epoch_rows, out / "curves.png")
        if truncated or (stop_after is not None and epochs_done >= stop_after):
            break
        if passes >= cfg.until_passes:
            log.info("stopping: %d validations in a row reached the target", passes)
            break

    elapsed = prior_s + time.monotonic() - started
    if best["epoch"] < 0:
        raise DataError(str(out), "", "no epoch was completed (raise --max-minutes or --epochs)")
    final = out / "weights.pt"
    from models.weights import load_weights

    state, meta = load_weights(out / "best.pt")
    meta = _final_meta(meta, cfg, best, elapsed, epochs_done)
    holder = build_model(
        cfg.variant, attention=cfg.attention, anchors=anchors_for(cfg.input_size), input_size=cfg.input_size
    )
    holder.load_state_dict(state)
    save_weights(final, holder, meta)
    return TrainResult(
        out,
        final,
        epochs_done,
        int(best["epoch"]),
        float(best["ap50"]),
        float(best["conf"]),
        dict(best["metrics"]),
        elapsed,
    )


def _reaches_target(v: Validation, cfg: TrainConfig) -> bool:
    """Whether a validation meets ``cfg.until_ap50`` / ``cfg.until_count_mae`` (False when neither is set)."""
    if cfg.until_ap50 is None and cfg.until_count_mae is None:
        return False
    ap50, mae = v.result.ap50, v.result.count_mae
    return (cfg.until_ap50 is None or (ap50 is not None and ap50 >= cfg.until_ap50)) and (
        cfg.until_count_mae is None or (mae is not None and mae <= cfg.until_count_mae)
    )


def _metrics(v: Validation) -> dict[str, float]:
    summary = v.result.summary()
    keys = (*QUALITY_KEYS, *COUNT_KEYS)
    return {f"val_{k}": float(summary[k]) for k in keys if summary.get(k) is not None} | {
        "val_images": v.result.images
    }


def _recipe(cfg: TrainConfig, elapsed: float, epochs_done: int) -> dict[str, Any]:
    config = asdict(cfg)
    command = config.pop("command")
    return {
        "command": command,
        "config": config,
        "epochs_done": epochs_done,
        "train_seconds": round(elapsed, 1),
        "device": cfg.device,
        "torch": str(torch.__version__),
    }


def _write_weights(
    path: Path, model: nn.Module, cfg: TrainConfig, best: dict[str, Any], elapsed: float
) -> None:
    meta = WeightsMeta.for_model(
        model,
        input_size=cfg.input_size,
        conf_threshold=float(best["conf"]),
        nms_threshold=cfg.nms_iou,
        recipe=_recipe(cfg, elapsed, int(best["epoch"])),
        metrics=dict(best["metrics"]),
    )
    save_weights(path, model, meta)


def _final_meta(
    meta: WeightsMeta, cfg: TrainConfig, best: dict[str, Any], elapsed: float, epochs_done: int
) -> WeightsMeta:
    from dataclasses import replace

    recipe = _recipe(cfg, elapsed, epochs_done) | {"best_epoch": int(best["epoch"])}
    return replace(meta, recipe=recipe, created="", sha256="")
