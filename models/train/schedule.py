"""Learning-rate schedule: linear warm-up, then cosine decay to a floor, stepped once per batch."""

from __future__ import annotations

import math

import torch
from torch.optim.lr_scheduler import LambdaLR


def warmup_cosine_factor(
    step: int, total_steps: int, warmup_steps: int, floor: float = 0.05, min_progress: float = 0.0
) -> float:
    """Multiplier of the base lr at optimiser step ``step`` (0-based).

    Rises linearly from ``1/warmup_steps`` to 1 over ``warmup_steps``, then follows a half cosine
    from 1 down to ``floor`` at ``total_steps``; stays at ``floor`` after that. ``min_progress``
    (in ``[0, 1]``) moves the cosine at least that far along: a time-limited run passes the
    fraction of its time budget used, so the rate anneals by the deadline whichever comes first.
    """
    if warmup_steps > 0 and step < warmup_steps:
        return (step + 1) / warmup_steps
    span = max(total_steps - warmup_steps, 1)
    progress = min(max((step - warmup_steps) / span, min_progress, 0.0), 1.0)
    return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


class TimeBudget:
    """Fraction of a time budget used, read by the schedule (0 when there is no budget)."""

    def __init__(self, budget_s: float | None, used_s: float = 0.0) -> None:
        self.budget_s, self.used_s = budget_s, used_s

    @property
    def fraction(self) -> float:
        return min(self.used_s / self.budget_s, 1.0) if self.budget_s else 0.0


def warmup_cosine(
    optimizer: torch.optim.Optimizer,
    total_steps: int,
    warmup_steps: int,
    floor: float = 0.05,
    budget: TimeBudget | None = None,
) -> LambdaLR:
    """A ``LambdaLR`` applying ``warmup_cosine_factor`` (its state dict resumes the position);
    with ``budget``, the cosine also follows the time used."""
    return LambdaLR(
        optimizer,
        lambda step: warmup_cosine_factor(
            step, total_steps, warmup_steps, floor, budget.fraction if budget is not None else 0.0
        ),
    )
