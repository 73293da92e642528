"""One backoff for every retry loop (cameras, history store, Zenoh session, ``occupancy watch``)."""

from __future__ import annotations

import random

import pytest

from clients.backoff import Backoff


def test_backoff_doubles_with_jitter_and_is_capped() -> None:
    backoff = Backoff(1.0, 30.0, rng=random.Random(3))
    delays = [backoff.next() for _ in range(12)]
    assert all(1.0 <= d <= 30.0 for d in delays)
    assert delays[0] <= 1.25 and 1.5 <= delays[1] <= 2.5 and 3.0 <= delays[2] <= 5.0
    assert all(22.5 <= d <= 30.0 for d in delays[6:])  # capped
    assert len({round(d, 6) for d in delays[1:5]}) == 4  # jittered
    backoff.reset()
    assert backoff.next() <= 1.25


def test_backoff_is_never_zero_nor_below_the_minimum() -> None:
    with pytest.raises(ValueError):
        Backoff(0.0, 30.0)
    backoff = Backoff(1.0, 30.0)
    delays = []
    for _ in range(200):
        delays.append(backoff.next())
        if len(delays) % 10 == 0:
            backoff.reset()
    assert min(delays) >= 1.0 and max(delays) <= 30.0


def test_backoff_iterates_to_its_cap_with_jitter() -> None:
    delays = Backoff(0.5, 5.0, jitter=0.2, rng=random.Random(1))
    values = [next(delays) for _ in range(8)]
    assert all(0.5 <= v <= 5.0 for v in values)
    assert values[0] < 0.61 and min(values[4:]) >= 4.0
