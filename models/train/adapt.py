"""Label-free site adaptation: the SARM weights fine-tuned on one camera's frames, labelled by the teacher.

``adapt(frames, init, out)``:

1. keeps distinct frames (``distinct_frames``: a frame too like the last one kept is skipped; at most
   ``max_frames``, spread evenly over the input),
2. holds back every ``1/holdout``-th of them, spread over time, for checking,
3. labels both parts with the fisheye teacher (``models.teacher.labels``: confident boxes are people,
   unsure ones are ignored); a frame that comes with a burst of the frames around it (``bursts``:
   the daemon takes one for each held-back frame) also gets labels refined across the burst
   (``models.teacher.refine``, each box keeping its own score: the teacher's misses filled in, its
   one-frame flickers dropped); the held-back frames and their bursts' frames go to
   ``holdout-counts/`` so refined, the held-back frames alone with their own labels to ``holdout/``,
4. measures the starting weights' agreement with the teacher on the held-back frames (AP50 and AP
   against ``holdout/``; the count error at the weights' own counting threshold against
   ``holdout-counts/``: less noisy than one teacher pass),
5. fine-tunes with ``models.train.train`` within ``minutes`` (the backbone frozen as its variant
   suggests; early, once the held-back AP50 reaches ``until_ap50`` twice in a row),
6. picks the counting threshold at which the weights' counts best match the refined counts of the
   held-back frames, and measures the agreement there, the count cross-fitted (each frame counted
   at a threshold chosen on the others: ``models.train.validate.cross_fitted_count_errors``),
7. writes the weights file with all of it in its metadata (``recipe["adapt"]``, ``metrics``).

The real frames of a user's camera never leave the machine; nothing here downloads anything.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import cv2
import numpy as np
import torch

from models.change import near_duplicate, thumbnail
from models.errors import DataError
from models.teacher.refine import RefineConfig
from models.weights import WeightsMeta, load_weights, save_weights

if TYPE_CHECKING:
    from models.teacher.labels import LabelSummary
    from models.train.loop import TrainConfig

log = logging.getLogger(__name__)
T = TypeVar("T")


FREEZE_BLOCKS = {"sarm-nanodet": 6, "sarm-mobilenetv2": 4}
"""Backbone blocks kept fixed while adapting: the pretrained features stay; 0 for other variants."""

HOLDOUT_COUNTS = "holdout-counts"
"""``work``'s folder of the held-back frames and their bursts' frames, labelled refined across each
burst: the count check's reference, on five times the frames of ``holdout/`` (which has the
held-back frames alone with the teacher's own labels, for the boxes' AP50 and the checks while
training). A count on ten frames moved by 0.45 a frame from one set to the next."""

BURST_REFINE = RefineConfig(rescore=False)
"""How a frame's labels are refined across its burst: each box keeps its own score (the track mean
cost AP50 on the office camera; own scores halved the count error, docs/LABELS.md)."""


@dataclass(frozen=True)
class AdaptConfig:
    """Settings of one adaptation (all recorded in the weights' metadata).

    Attributes:
        minutes: fine-tuning budget (labelling takes about a second a frame on top).
        max_frames: frames kept at most (evenly spread when more are distinct).
        min_change: mean absolute grey-level difference (0-255) of 64x64 thumbnails, at a lit
            room's contrast (``near_duplicate``), under which a frame counts as a near-duplicate of
            the last one kept.
        holdout: share of the kept frames held back for checking (at least one frame).
        floor: lowest teacher score kept (as ignored); conf: teacher score from which a box is a person
            (None: the teacher's counting threshold).
        lr, batch, warmup_steps, low_light, seed, threads: passed to ``models.train.TrainConfig``.
            ``lr`` 1e-2: on the office camera's frames (43 to train on, 11 held back, 40 epochs) the
            agreement with the teacher reached AP50 0.62 at 1e-3, 0.67 at 3e-3, 0.74 at 1e-2; 2e-2
            diverged (the study: ``docs/LIFECYCLE.md``).
        until_ap50: stop fine-tuning early once two validations in a row reach this AP50 on the
            held-back frames (the lifecycle's bar; None: train for all of ``minutes``).
        val_images: images trained between validations on the held-back frames (at least an epoch).
    """

    minutes: float = 30.0
    max_frames: int = 200
    min_change: float = 2.0
    holdout: float = 0.2
    floor: float = 0.2
    conf: float | None = None
    lr: float = 1e-2
    batch: int = 8
    warmup_steps: int = 50
    low_light: float = 0.25
    seed: int = 0
    threads: int | None = None
    until_ap50: float | None = None
    val_images: int = 160

    def __post_init__(self) -> None:
        if not 0.0 < self.minutes <= 24 * 60:
            raise ValueError(f"minutes must be in (0, 1440], got {self.minutes}")
        if self.max_frames < 2:
            raise ValueError(f"max_frames must be at least 2, got {self.max_frames}")
        if not 0.0 < self.holdout < 1.0:
            raise ValueError(f"holdout must be in (0, 1), got {self.holdout}")
        if self.min_change < 0:
            raise ValueError(f"min_change must not be negative, got {self.min_change}")
        if self.until_ap50 is not None and not 0.0 < self.until_ap50 <= 1.0:
            raise ValueError(f"until_ap50 must be in (0, 1], got {self.until_ap50}")


@dataclass(frozen=True)
class AdaptResult:
    """What ``adapt`` wrote and measured (``before``/``after``: agreement with the teacher on the
    held-back frames: ``ap50``, ``ap``, ``count_mae``, ``conf``)."""

    weights: Path
    frames: int
    train_frames: int
    holdout_frames: int
    skipped_duplicates: int
    before: dict[str, float]
    after: dict[str, float]
    label_seconds: float
    train_seconds: float
    extra: dict[str, Any] = field(default_factory=dict)


def distinct_frames(
    frames: Iterable[tuple[str, np.ndarray]], *, max_frames: int, min_change: float
) -> tuple[list[tuple[str, bytes]], int]:
    """The frames that differ from the last one kept, at most ``max_frames`` of them spread evenly
    over the input, as JPEG bytes (a camera's frames at 2048x2048 would otherwise hold gigabytes);
    and how many near-duplicates were skipped. Frames are ``(name, [H, W, 3] uint8 BGR)``.

    To bound memory, once ``2 * max_frames`` distinct frames are held every second one is dropped and
    only every second later one is considered (the spread stays even).
    """
    kept: list[tuple[str, bytes]] = []
    last: np.ndarray | None = None
    skipped = 0
    stride, seen = 1, 0
    for name, image in frames:
        thumb = thumbnail(image)
        if near_duplicate(thumb, last, min_change):
            skipped += 1
            continue
        last = thumb
        seen += 1
        if (seen - 1) % stride:
            continue
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])
        if not ok:
            raise DataError(name, "", "cannot encode the frame")
        kept.append((name, jpeg.tobytes()))
        if len(kept) >= 2 * max_frames:
            kept = kept[::2]
            stride *= 2
    if len(kept) > max_frames:
        picks = np.linspace(0, len(kept) - 1, max_frames).round().astype(int)
        kept = [kept[i] for i in sorted(set(picks.tolist()))]
    return kept, skipped


def too_few_frames(kept: int, skipped: int, min_change: float) -> str:
    """Why ``kept`` distinct frames (``skipped`` near-duplicates left out) are too few, and what to do."""
    if skipped and min_change > 0:
        return (
            f"need at least 2 distinct frames, got {kept} ({skipped} near-duplicates skipped at --min-change "
            f"{min_change:g}); --min-change 0 keeps them all, or take frames further apart (--every N)"
        )
    return f"need at least 2 distinct frames, got {kept}; give more frames (more files, or a longer video)"


def decoded(frames: Iterable[tuple[str, bytes]]) -> Iterator[tuple[str, np.ndarray]]:
    """``(name, JPEG bytes)`` -> ``(name, [H, W, 3] uint8 BGR)``, one at a time."""
    for name, jpeg in frames:
        image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise DataError(name, "", "cannot decode the frame")
        yield name, image


def held_back(index: int, share: float) -> bool:
    """Whether the ``index``-th frame (from 0) of a set is one ``split_holdout`` holds back (of a set of
    at least 3; a set of 2 holds back its second)."""
    step = max(2, round(1.0 / share))
    return index % step == step // 2


def split_holdout(frames: list[T], share: float) -> tuple[list[T], list[T]]:
    """``(train, held)``: every ``round(1/share)``-th frame held back (spread over time), at least one."""
    if len(frames) < 2:
        raise DataError("adapt", "frames", f"need at least 2 distinct frames, got {len(frames)}")
    held_idx = {i for i in range(len(frames)) if held_back(i, share)} or {len(frames) // 2}
    train = [f for i, f in enumerate(frames) if i not in held_idx]
    held = [f for i, f in enumerate(frames) if i in held_idx]
    return train, held


def agreement(
    weights: Path, holdout_dir: Path, *, conf: float | None = None, counts_dir: Path | None = None
) -> dict[str, float]:
    """A weights file against the teacher's labels of ``holdout_dir``: ``ap50``, ``ap``, and
    ``count_mae`` / ``count_bias`` at ``conf``; with ``conf=None`` the threshold that best matches
    the teacher's counts there, the count figures then cross-fitted (``cross_fitted_count_errors``:
    each frame counted at a threshold chosen on the other frames, so the check is not fitted). The
    counts (and the threshold) are checked against ``counts_dir``'s labels when given (the same
    frames' labels refined across their bursts), the boxes always against ``holdout_dir``'s."""
    from models.train.validate import ValidationSet, cross_fitted_count_errors, validate

    state, meta = load_weights(weights)
    model = _model_with(state, meta).eval()
    data = ValidationSet.load(holdout_dir, meta.input_size)
    v = validate(model, data, nms_iou=meta.nms_threshold, conf=conf)
    s = v.result.summary()
    if counts_dir is not None:
        v = validate(
            model, ValidationSet.load(counts_dir, meta.input_size), nms_iou=meta.nms_threshold, conf=conf
        )
    if conf is None:
        errors = cross_fitted_count_errors(v.result, group=burst_of if counts_dir is not None else None)
    else:
        errors = v.result.count_errors_at(v.conf)
    return {
        "ap50": float(s["ap50"] or 0.0),
        "ap": float(s["ap"] or 0.0),
        "count_mae": float(np.abs(errors).mean()) if errors.size else 0.0,
        "count_bias": float(errors.mean()) if errors.size else 0.0,
        "conf": float(v.conf),
    }


BURST_MARK = "~"
"""Between a frame's name and a burst offset in the names of its burst's frames: ``frame_00002~-1``."""


def burst_of(image_id: object) -> str:
    """The frame whose burst an image of ``holdout-counts/`` belongs to: ``frame_00002`` for
    ``frame_00002``, ``frame_00002~-1`` and ``frame_00002~+2`` (the names ``adapt`` gives them)."""
    return str(image_id).partition(BURST_MARK)[0]


def fine_tuning_config(
    init: Path, train_dir: Path, holdout_dir: Path, out: Path, cfg: AdaptConfig, train_frames: int
) -> TrainConfig:
    """The ``TrainConfig`` that fine-tunes the weights file ``init`` on ``train_dir``'s labelled frames
    (``train_frames`` of them), checked on ``holdout_dir``, within ``cfg.minutes``: the network and
    its loss as the weights were trained, the settings of ``cfg``."""
    from models.train.loop import TrainConfig

    _, meta = load_weights(init)
    config = meta.recipe.get("config", {}) if isinstance(meta.recipe, dict) else {}
    return TrainConfig(
        data=[str(train_dir)],
        val=str(holdout_dir),
        out=str(out),
        variant=meta.variant,
        attention=meta.attention,
        input_size=meta.input_size,
        batch=min(cfg.batch, max(1, train_frames)),
        epochs=10_000,
        lr=cfg.lr,
        warmup_steps=cfg.warmup_steps,
        pretrained=False,
        init=str(init),
        freeze_blocks=FREEZE_BLOCKS.get(meta.variant, 0),
        low_light=cfg.low_light,
        nms_iou=meta.nms_threshold,
        anchor_ratio=config.get("anchor_ratio"),
        conf_target=config.get("conf_target", "one"),
        seed=cfg.seed,
        threads=cfg.threads,
        max_minutes=cfg.minutes,
        val_every=max(1, math.ceil(cfg.val_images / max(1, train_frames))),
        until_ap50=cfg.until_ap50,
        command="occupancy adapt",
    )


def adapt(
    frames: Iterable[tuple[str, np.ndarray]],
    init: Path,
    out: Path,
    work: Path,
    cfg: AdaptConfig = AdaptConfig(),
    *,
    sources: list[str] | None = None,
    progress: bool = True,
    bursts: Callable[[str], list[tuple[int, np.ndarray]]] | None = None,
) -> AdaptResult:
    """Adapt the weights file ``init`` to the camera that ``frames`` come from; write ``out``.

    ``work`` receives the labelled frames (``train/``, ``holdout/``) and the training run (``run/``).
    ``sources`` (credentials already removed) are recorded in the metadata. ``bursts(name)``: the
    frames of frame ``name``'s burst as ``(offset in frames from it, [H, W, 3] uint8 BGR)``, [] for
    none; they only refine its labels. Raises ``DataError`` for too few frames or unusable
    weights.
    """
    from tqdm import tqdm

    from models.teacher import TeacherConfig, load_teacher
    from models.teacher.labels import Burst, LabelOutput, label_bursts
    from models.train.loop import train

    _, init_meta = load_weights(init)
    kept, skipped = distinct_frames(frames, max_frames=cfg.max_frames, min_change=cfg.min_change)
    if len(kept) < 2:
        raise DataError("adapt", "frames", too_few_frames(len(kept), skipped, cfg.min_change))
    train_frames, held_frames = split_holdout(kept, cfg.holdout)
    conf = TeacherConfig().conf_threshold if cfg.conf is None else cfg.conf
    teacher = load_teacher(conf_threshold=cfg.floor, threads=cfg.threads)
    started = time.monotonic()

    def with_bursts(items: list[tuple[str, bytes]], what: str) -> Iterator[Burst]:
        bar = tqdm(items, desc=f"labelling {what}", unit="frame", disable=not progress)
        for name, image in decoded(bar):
            others = [
                (float(k), f"{name}{BURST_MARK}{k:+d}", im) for k, im in (bursts(name) if bursts else []) if k
            ]
            frames = sorted([(0.0, name, image), *others], key=lambda f: f[0])
            yield [(n, im, t) for t, n, im in frames]

    def label(
        labeller: Any, items: list[tuple[str, bytes]], what: str, *outputs: LabelOutput
    ) -> LabelSummary:
        main, *also = outputs
        return label_bursts(labeller, with_bursts(items, what), main.folder, conf=conf, floor=cfg.floor,
                            refine=BURST_REFINE, only_at=main.only_at, also=also)  # fmt: skip

    train_labels = label(teacher, train_frames, "training frames", LabelOutput(work / "train", only_at=0.0))
    held_labels = label(teacher, held_frames, "held-back frames", LabelOutput(work / HOLDOUT_COUNTS),
                        LabelOutput(work / "holdout", refined=False, only_at=0.0))  # fmt: skip
    label_seconds = time.monotonic() - started
    del teacher
    before = agreement(
        init, work / "holdout", conf=init_meta.conf_threshold, counts_dir=work / HOLDOUT_COUNTS
    )
    log.info("before adapting: %s", before)

    tcfg = fine_tuning_config(init, work / "train", work / "holdout", work / "run", cfg, len(train_frames))
    trained = train(tcfg, progress=progress)
    after = agreement(trained.weights, work / "holdout", counts_dir=work / HOLDOUT_COUNTS)
    log.info("after adapting: %s", after)

    state, meta = load_weights(trained.weights)
    record = {
        "sources": sources or [],
        "init": str(init),
        "init_sha256": init_meta.sha256,
        "frames": len(kept),
        "train_frames": train_labels.frames,
        "holdout_frames": len(held_frames),
        "holdout_count_frames": held_labels.frames,
        "skipped_duplicates": skipped,
        "teacher_people": train_labels.people + held_labels.people,
        "teacher_filled": train_labels.filled + held_labels.filled,
        "teacher_dropped": train_labels.dropped + held_labels.dropped,
        "teacher_conf": conf,
        "teacher_floor": cfg.floor,
        "before": before,
        "after": after,
        "label_seconds": round(label_seconds, 1),
        "train_seconds": round(trained.elapsed_s, 1),
        "settings": asdict(cfg),
    }
    recipe = {**meta.recipe, "adapt": record}
    metrics = {**meta.metrics, **{f"holdout_{k}": v for k, v in after.items()}}
    model = _model_with(state, meta)
    final = replace(meta, conf_threshold=after["conf"], recipe=recipe, metrics=metrics, created="", sha256="")
    save_weights(out, model, final)
    return AdaptResult(
        out,
        len(kept),
        train_labels.frames,
        len(held_frames),
        skipped,
        before,
        after,
        label_seconds,
        trained.elapsed_s,
    )


def _model_with(state: dict[str, torch.Tensor], meta: WeightsMeta) -> torch.nn.Module:
    from models.net import build_model

    model = build_model(meta.variant, attention=meta.attention, input_size=meta.input_size)
    model.load_state_dict(state)
    return model
