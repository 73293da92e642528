"""Teacher labels refined across time: a short burst of consecutive frames, linked by the tracker.

One frame's teacher boxes miss people now and then and see a flicker now and then; a burst of
consecutive frames (say 5 at the camera's rate) shows which is which. ``refine_burst`` runs the
project's tracker (``models.track.Tracker``) once forward over the burst's detections and then:

* a track seen in at least ``min_fraction`` of the burst's frames fills the frames where it was
  missed: between two of its boxes with the rotated box interpolated in time (centre and sides
  linearly, the angle on the 180-degree circle: ``models.fusion.mean_boxes``), before its first or
  after its last box with that box held; such boxes are marked ``filled``. A fill that overlaps a
  box already in its frame (or a better fill) by ``overlap`` (rotated IoU; the teacher's ONMS
  threshold, so no two boxes overlap more than the teacher's own would) is not added: the person is
  most likely there already, in another track;
* a track seen in one frame only of a burst of at least ``min_burst_to_drop`` frames is dropped: at
  the camera's rate nobody is there for one frame only, so it is a flicker, and dropping it (rather
  than keeping it as an ignored box) also keeps it out of the count a label set implies;
* every box of a track, filled or not, takes the track's mean score (``rescore``).

Forward once, with a gap filler, rather than forward and backward: the backward pass of published
track recovery brings back the frames before a track was confirmed, and here the tracker confirms
every box at birth (``confirm_hits`` 1) and keeps a lost track for the whole burst, so there is no
such lag to recover; a second pass would only add a second set of associations to reconcile.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from models.boxes import BOX_DIM
from models.fusion import mean_boxes
from models.iou import rotated_iou
from models.nms import onms
from models.track.tracker import Tracker, TrackerConfig

TEACHER = "teacher"
FILLED = "filled"


@dataclass(frozen=True)
class RefineConfig:
    """How a burst's teacher boxes are refined.

    Attributes:
        min_fraction: a track seen in at least this share of the burst's frames fills the others.
        min_burst_to_drop: a track seen in one frame only is dropped in bursts of at least this many
            frames (a shorter burst says too little).
        overlap: a fill whose rotated IoU with a box of its frame reaches this is not added (the
            teacher's ONMS threshold, ``TeacherConfig.nms_threshold``).
        rescore: every box of a track takes the track's mean score (else each keeps its own; fills
            take the mean).
    """

    min_fraction: float = 0.6
    min_burst_to_drop: int = 3
    overlap: float = 0.4
    rescore: bool = True

    def __post_init__(self) -> None:
        if not 0.0 < self.min_fraction <= 1.0:
            raise ValueError(f"min_fraction must be in (0, 1], got {self.min_fraction}")
        if not 0.0 < self.overlap <= 1.0:
            raise ValueError(f"overlap must be in (0, 1], got {self.overlap}")


@dataclass(frozen=True)
class BurstFrame:
    """One frame's teacher detections: ``boxes`` ``[N, 5]``, ``scores`` ``[N]``, ``time`` (seconds or
    frame index: only differences matter)."""

    boxes: np.ndarray
    scores: np.ndarray
    time: float


@dataclass(frozen=True)
class RefinedFrame:
    """One frame's refined labels: ``boxes`` ``[M, 5]`` float64, ``scores`` ``[M]`` float64, ``filled``
    ``[M]`` bool (interpolated or held, not the teacher's), ``track`` ``[M]`` int64 (the burst's track)."""

    boxes: np.ndarray
    scores: np.ndarray
    filled: np.ndarray
    track: np.ndarray

    @property
    def sources(self) -> list[str]:
        """``"teacher"`` or ``"filled"`` for each box."""
        return [FILLED if f else TEACHER for f in self.filled.tolist()]


def burst_tracker(width: int, height: int, frames: int) -> Tracker:
    """A tracker for a ``frames``-frame burst of a ``width`` x ``height`` fisheye image: every box
    takes part and is confirmed at birth; a lost track lives through the burst, rim or not."""
    config = TrackerConfig.for_image(
        width,
        height,
        high_score=0.0,
        low_score=0.0,
        birth_score=0.0,
        tentative_score=0.0,
        confirm_hits=1,
        max_lost=frames,
        rim_max_lost=frames,
        exit_max_lost=None,
    )
    return Tracker(config)


def link_burst(frames: Sequence[BurstFrame], width: int, height: int) -> list[np.ndarray]:
    """``[N_f]`` int64 track ids (from 1) of each frame's boxes, one forward tracker pass."""
    tracker = burst_tracker(width, height, len(frames))
    return [tracker.update(f.boxes, f.scores).track_ids.copy() for f in frames]


def refine_burst(
    frames: Sequence[BurstFrame], width: int, height: int, config: RefineConfig | None = None
) -> list[RefinedFrame]:
    """Refine a burst of consecutive frames' teacher boxes (see the module docstring).

    Args:
        frames: the burst's frames in time order (``BurstFrame``: ``[N_f, 5]`` boxes, ``[N_f]`` scores).
        width, height: the frames' size in pixels (the tracker's fisheye centre and radius).
        config: the refinement settings.

    Returns:
        One ``RefinedFrame`` per input frame: its kept teacher boxes first (input order), then fills.
    """
    cfg = config or RefineConfig()
    n = len(frames)
    boxes = [np.asarray(f.boxes, np.float64).reshape(-1, BOX_DIM) for f in frames]
    scores = [np.asarray(f.scores, np.float64).reshape(-1) for f in frames]
    times = np.array([f.time for f in frames], dtype=np.float64)
    if n > 1 and not np.all(np.diff(times) > 0):
        raise ValueError(f"refine_burst: frame times must increase, got {times.tolist()}")
    ids = link_burst([BurstFrame(b, s, 0.0) for b, s in zip(boxes, scores, strict=True)], width, height)
    all_ids = np.concatenate(ids) if n else np.zeros(0, np.int64)
    all_scores = np.concatenate(scores) if n else np.zeros(0)
    n_tracks = int(all_ids.max()) + 1 if all_ids.size else 1
    hits = np.bincount(all_ids, minlength=n_tracks)
    mean = np.bincount(all_ids, weights=all_scores, minlength=n_tracks) / np.maximum(hits, 1)
    single = (hits == 1) & (n >= cfg.min_burst_to_drop)
    kept = [
        RefinedFrame(*_kept(b, s, i, single, mean, cfg.rescore))
        for b, s, i in zip(boxes, scores, ids, strict=True)
    ]
    fills = _fills(boxes, ids, times, hits >= cfg.min_fraction * n, mean)
    return [_add_fills(frame, fill, cfg.overlap) for frame, fill in zip(kept, fills, strict=True)]


def _kept(
    boxes: np.ndarray,
    scores: np.ndarray,
    ids: np.ndarray,
    single: np.ndarray,
    mean: np.ndarray,
    rescore: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One frame's teacher boxes less the single-frame tracks, rescored."""
    keep = ~single[ids]
    new_scores = mean[ids[keep]] if rescore else scores[keep]
    return boxes[keep], new_scores, np.zeros(int(keep.sum()), bool), ids[keep]


def _fills(
    boxes: list[np.ndarray], ids: list[np.ndarray], times: np.ndarray, steady: np.ndarray, mean: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per frame ``([F, 5] boxes, [F] scores, [F] track)`` of the steady tracks missed there: each
    fill mixes the track's boxes in the nearest frames before and after it (weight by time), or
    holds the nearest box where there is none on one side."""
    n = len(boxes)
    rows: list[tuple[int, int, np.ndarray, np.ndarray, float]] = []  # frame, track, box a, box b, weight of b
    for t in np.flatnonzero(steady).tolist():
        at = {f: int(np.flatnonzero(ids[f] == t)[0]) for f in range(n) if (ids[f] == t).any()}
        seen = np.array(sorted(at))
        for f in sorted(set(range(n)) - set(at)):
            pos = int(np.searchsorted(seen, f))
            a, b = int(seen[max(pos - 1, 0)]), int(seen[min(pos, len(seen) - 1)])
            u = 0.0 if a == b else float((times[f] - times[a]) / (times[b] - times[a]))
            rows.append((f, t, boxes[a][at[a]], boxes[b][at[b]], u))
    out = [(np.zeros((0, BOX_DIM)), np.zeros(0), np.zeros(0, np.int64)) for _ in range(n)]
    if not rows:
        return out
    k = len(rows)
    pair = torch.from_numpy(np.stack([r[2] for r in rows] + [r[3] for r in rows]))
    later = torch.tensor([r[4] for r in rows], dtype=torch.float64)
    groups = torch.arange(k).repeat(2)
    filled = mean_boxes(pair, torch.cat([1.0 - later, later]), groups, pair[:k]).numpy()
    where = np.array([r[0] for r in rows])
    track = np.array([r[1] for r in rows], dtype=np.int64)
    for f in np.unique(where).tolist():
        mine = where == f
        out[f] = (filled[mine], mean[track[mine]], track[mine])
    return out


def _add_fills(
    frame: RefinedFrame, fill: tuple[np.ndarray, np.ndarray, np.ndarray], overlap: float
) -> RefinedFrame:
    """``frame`` with those of its fills that overlap none of its boxes, nor a better fill, by ``overlap``."""
    boxes, scores, track = fill
    if not len(boxes):
        return frame
    candidates = torch.from_numpy(boxes)
    free = np.ones(len(boxes), bool)
    if len(frame.boxes):
        free = rotated_iou(candidates, torch.from_numpy(frame.boxes)).amax(dim=1).numpy() < overlap
    rows = np.flatnonzero(free)
    rows = rows[onms(candidates[rows], torch.from_numpy(scores[rows]), overlap).numpy()]
    return RefinedFrame(
        np.concatenate([frame.boxes, boxes[rows]]),
        np.concatenate([frame.scores, scores[rows]]),
        np.concatenate([frame.filled, np.ones(len(rows), bool)]),
        np.concatenate([frame.track, track[rows]]),
    )
