"""Multi-object tracking of rotated person boxes by detection, in the spirit of ByteTrack.

Each ``Tracker.update(boxes, scores)`` takes one frame's detections (``[N, 5]`` boxes
``[cx, cy, w, h, degrees clockwise]`` in pixels, ``[N]`` scores) and returns which track each box
belongs to. Association runs in stages, each a ``scipy.optimize.linear_sum_assignment`` on a cost of
``1 - rotated IoU`` plus a centre-distance term, gated so that far-apart pairs never match:

1. confident boxes (``score >= high_score``) against the confirmed tracks, visible or lost;
2. the remaining low-score boxes (``low_score <= score < high_score``) against the confirmed tracks
   still unmatched and seen last frame (a partly hidden person keeps their track);
3. the boxes left over scoring at least ``tentative_score`` against the tentative tracks; the rest
   with ``score >= birth_score`` start tentative tracks.

A tentative track is confirmed after ``confirm_hits`` consecutive matched frames, once the mean score
of its boxes reaches ``confirm_score`` or it has moved ``confirm_travel`` from where it started, and
only then gets its public id (ids count from 1 without gaps); one missed frame ends it. A confirmed
track missing for more than ``max_lost`` frames is dropped. Motion: ``models.track.motion.FisheyeMotion``.

Appearance: ``update(boxes, scores, descriptors)`` may also take each box's colour descriptor
(``models.track.appearance.box_colours`` of the frame); each track keeps an exponential moving
average of its boxes' descriptors, and a track missed last frame is not matched to a box whose colours
differ by more than ``appearance_lost_gate``, unless the box overlaps another box by more than
``appearance_overlap`` (``appearance_weight`` adds the colour distance to the cost, off by default). Without descriptors the tracker is motion-only, as before.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from models.boxes import BOX_DIM
from models.iou import np_box_table, np_near_pairs, np_table_iou, rotated_iou
from models.track.appearance import colour_distance
from models.track.motion import Array, FisheyeMotion

_INFEASIBLE = 1e6


@dataclass(frozen=True)
class TrackerConfig:
    """Birth, confirmation, loss and association settings.

    Where each default comes from (the runs that chose it): BENCHMARKS.md, "Where `TrackerConfig`'s
    defaults come from".

    Attributes:
        high_score: detections at or above this score go to the first association stage.
        low_score: detections below this are ignored; between the two they may only extend tracks.
        birth_score: the least score of a detection that starts a new track.
        confirm_hits: consecutive matched frames before a track is confirmed and gets an id.
        max_lost: frames a confirmed track survives without a match (then it is dropped).
        rim_max_lost: the same for a track lost beyond ``rim_radius``: people leave the view, and
            rooms through their doors, at the rim of a ceiling fisheye image, so a track lost there
            is soon dropped rather than handed to the next person who comes in at the same place.
        rim_radius: where the rim starts, as a share of the image-circle radius.
        exit_max_lost: the same for a track lost beyond ``rim_radius`` while heading out (its
            velocity away from the centre at least ``exit_speed``): the person has most likely
            walked out of a door there (``None``: ``rim_max_lost``).
        exit_speed: the least outward speed of a track heading out, as a share of the
            image-circle radius per frame (1/300: 1 px per frame at 608 x 608, 3.4 at 2048 x 2048).
        max_cost: pairs whose cost exceeds this are never matched (cost is ``1 - IoU`` plus
            ``distance_weight`` times the gated centre distance; 0 is a perfect match).
        distance_weight: weight of the centre-distance term in the cost.
        gate: a pair is gated out when the centre distance exceeds ``gate`` times the larger of the
            box's size ``sqrt(w * h)`` and three predicted-position standard deviations, pixels.
        low_max_cost: ``max_cost`` of the low-score stage (stricter: such boxes are less certain).
        size_smoothing: weight of the new detection in the exponential average of ``w`` and ``h``.
        first_frame_confirms: boxes of the very first frame scoring at least ``confirm_score`` are
            confirmed at once (no warm-up); the others earn their ids as later boxes do.
        tentative_score: the least score of a box that may extend a tentative track (``None``:
            ``high_score``); below ``birth_score`` it lets a person who scores low keep a track
            while it earns its id.
        confirm_score: a tentative track with ``confirm_hits`` matches is confirmed only once the
            mean score of its matched boxes reaches this, or it has travelled ``confirm_travel``;
            until then it stays tentative (no id, not reported). A persistent false box (clothes
            on a chair, a poster) scores low and never moves, so it never gets an id.
        confirm_travel: the distance from its first box's centre, as a share of the image-circle
            radius (``motion.radius``), that confirms a tentative track whatever its mean score
            (people walk in; furniture does not).
        appearance_weight: weight of the colour distance (``models.track.appearance``: the mean
            absolute difference of a box's descriptor and the track's running one) added to the cost
            of every stage; 0 (default): the colours only gate (``python -m models.track.replay
            --appearance-weight`` compares weights).
        appearance_smoothing: weight of a matched box's descriptor in the track's exponential
            moving average of its descriptors.
        appearance_lost_gate: pairs of a track missed last frame and a box whose colour distance
            exceeds this never match (re-association after a miss: the next person through a door,
            or the neighbour of a seated person the detector missed, must not take the id).
        appearance_overlap: a box whose rotated IoU with another box of the frame exceeds this is
            not gated and does not update its track's colours (its pixels are partly another
            person's); 1: every box is gated.
        motion: the motion model (principal point, image radius, noise).
    """

    high_score: float = 0.5
    low_score: float = 0.1
    birth_score: float = 0.6
    confirm_hits: int = 2
    max_lost: int = 15
    rim_max_lost: int = 5
    exit_max_lost: int | None = 1
    exit_speed: float = 1.0 / 300.0
    rim_radius: float = 0.6
    max_cost: float = 1.2
    distance_weight: float = 0.5
    gate: float = 1.5
    low_max_cost: float = 0.9
    size_smoothing: float = 0.5
    first_frame_confirms: bool = True
    tentative_score: float | None = None
    confirm_score: float = 0.0
    confirm_travel: float = float("inf")
    appearance_weight: float = 0.0
    appearance_smoothing: float = 0.2
    appearance_lost_gate: float = 0.02
    appearance_overlap: float = 0.1
    motion: FisheyeMotion = field(default_factory=FisheyeMotion)

    def __post_init__(self) -> None:
        if not 0.0 <= self.low_score <= self.high_score <= 1.0:
            raise ValueError(
                f"need 0 <= low_score <= high_score <= 1, got {self.low_score}, {self.high_score}"
            )
        if self.confirm_hits < 1 or self.max_lost < 0:
            raise ValueError(
                f"confirm_hits must be >= 1 and max_lost >= 0, got {self.confirm_hits}, {self.max_lost}"
            )

    @property
    def uses_appearance(self) -> bool:
        """Whether colour descriptors, when given, change the association (and are worth computing)."""
        return self.appearance_weight > 0.0 or np.isfinite(self.appearance_lost_gate)

    @classmethod
    def for_image(cls, width: int, height: int, **kwargs: object) -> TrackerConfig:
        """Settings for a ``width`` x ``height`` fisheye image: the centre and radius from its size."""
        motion = kwargs.pop("motion", None)
        if motion is None:
            motion = FisheyeMotion(centre=(width / 2.0, height / 2.0), radius=min(width, height) / 2.0)
        return cls(motion=motion, **kwargs)  # type: ignore[arg-type]


@dataclass
class Track:
    """One person's track.

    ``box`` is the last matched (or, while lost, predicted) ``[5]`` box; ``track_id`` is 0 until the
    track is confirmed. ``hits`` counts matched frames, ``lost`` the frames since the last match;
    ``score_sum`` is the sum of the matched boxes' scores, ``origin`` the first box's centre and
    ``travel`` the farthest a matched box's centre has been from it (pixels); ``feature`` the running
    average of its matched boxes' colour descriptors (None without descriptors).
    """

    track_id: int
    box: Array
    score: float
    hits: int = 1
    lost: int = 0
    confirmed: bool = False
    age: int = 1
    score_sum: float | None = None
    origin: tuple[float, float] | None = None
    travel: float = 0.0
    feature: Array | None = None

    def __post_init__(self) -> None:
        if self.score_sum is None:
            self.score_sum = self.score * self.hits
        if self.origin is None:
            self.origin = (float(self.box[0]), float(self.box[1]))

    @property
    def mean_score(self) -> float:
        """The mean score of the track's matched boxes."""
        return (self.score_sum or 0.0) / max(self.hits, 1)


@dataclass(frozen=True)
class TrackResult:
    """What ``Tracker.update`` found in one frame.

    Attributes:
        track_ids: ``[N]`` int64, the confirmed track id of each input box, 0 for boxes in no
            confirmed track (tentative, below ``low_score``, or unmatched low-score boxes).
        tracks: the confirmed tracks matched this frame, in id order.
        lost: the confirmed tracks not matched this frame but still alive.
        frame: the index of this frame (0 for the first update).
    """

    track_ids: Array
    tracks: list[Track]
    lost: list[Track]
    frame: int

    @property
    def boxes(self) -> Array:
        """``[K, 5]`` boxes of ``tracks`` (their matched detections, size-smoothed)."""
        return np.stack([t.box for t in self.tracks]) if self.tracks else np.zeros((0, BOX_DIM))

    @property
    def ids(self) -> Array:
        """``[K]`` ids of ``tracks``."""
        return np.array([t.track_id for t in self.tracks], dtype=np.int64)


class Tracker:
    """Rotated-box multi-object tracker; one instance per camera (not thread-safe)."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self.tracks: list[Track] = []
        self._mean = np.zeros((0, 4))
        self._cov = np.zeros((0, 2, 2))
        self._next_id = 1
        self.frame = -1

    def reset(self) -> None:
        """Forget every track (ids start again from 1)."""
        self.__init__(self.config)  # type: ignore[misc]

    # -- association --------------------------------------------------------------------------------
    def _cost(
        self,
        track_idx: Array,
        pred: Array,
        boxes: Array,
        det_idx: Array,
        std: Array,
        desc: Array | None = None,
        mixed: Array | None = None,
    ) -> Array:
        """``[len(track_idx), len(det_idx)]`` cost of predicted boxes against detections (``desc``:
        the detections' ``[N, D]`` colour descriptors, or None; ``mixed``: ``[N]`` boxes whose colours
        are not gated, see ``_mixed``)."""
        a, b = pred[track_idx], boxes[det_idx]
        if not len(a) or not len(b):
            return np.zeros((len(a), len(b)))
        iou = rotated_iou(torch.from_numpy(a), torch.from_numpy(b)).numpy()
        dist = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
        size = np.sqrt(np.maximum(a[:, 2] * a[:, 3], 1.0))
        reach = self.config.gate * np.maximum(size, 3.0 * std[track_idx])  # [T] pixels
        norm = dist / reach[:, None]
        cost = 1.0 - iou + self.config.distance_weight * np.minimum(norm, 1.0)
        cost[(norm > 1.0) & (iou <= 0.0)] = _INFEASIBLE
        if desc is not None and self.config.uses_appearance:
            gated = np.ones(len(det_idx), dtype=bool) if mixed is None else ~mixed[det_idx]
            self._appearance(cost, track_idx, desc[det_idx], gated)
        return cost

    def _appearance(self, cost: Array, track_idx: Array, desc: Array, gated: Array) -> None:
        """Add the colour term to ``cost`` in place for the tracks that have a descriptor, and the
        gates for the detections where ``gated`` (``[D]`` bool). Only the rows it can change are
        computed: with no colour weight, those of tracks missed last frame."""
        cfg = self.config
        every = cfg.appearance_weight > 0.0
        rows, feats, lost = [], [], []
        for k, i in enumerate(track_idx.tolist()):
            track = self.tracks[i]
            if track.feature is not None and (every or track.lost > 0):
                rows.append(k)
                feats.append(track.feature)
                lost.append(track.lost > 0)
        if not rows:
            return
        dist = colour_distance(np.stack(feats), desc)
        gate = np.where(lost, cfg.appearance_lost_gate, np.inf)
        sub = cost[rows] + cfg.appearance_weight * dist
        sub[(dist > gate[:, None]) & gated[None, :]] = _INFEASIBLE
        cost[rows] = np.minimum(sub, _INFEASIBLE)

    def _mixed(self, boxes: Array, scores: Array) -> Array:
        """``[N]`` whether each box overlaps another box of the frame (at ``low_score`` or more) by
        more than ``appearance_overlap`` (rotated IoU): its colours are partly the other person's."""
        mixed = np.zeros(len(boxes), dtype=bool)
        limit = self.config.appearance_overlap
        if limit < 1.0 and len(boxes) > 1:
            table = np_box_table(boxes)
            alive = np.flatnonzero(boxes[:, 2] * boxes[:, 3] > 0)
            i, j = np_near_pairs(table, alive, alive, min_iou=limit, after=True)  # i < j, may exceed it
            if i.size:
                over = np_table_iou(np.take(table, i, axis=1), np.take(table, j, axis=1)) > limit
                low = self.config.low_score
                mixed[i[over & (scores[j] >= low)]] = True
                mixed[j[over & (scores[i] >= low)]] = True
        return mixed

    @staticmethod
    def _assign(cost: Array, max_cost: float) -> list[tuple[int, int]]:
        """Minimum-cost matching of a ``[T, D]`` cost matrix -> ``(row, column)`` pairs under ``max_cost``."""
        if not cost.size:
            return []
        rows, cols = linear_sum_assignment(cost)
        return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if cost[r, c] <= max_cost]

    def _max_lost(self, box: Array, velocity: Array) -> int:
        """``max_lost`` for a track whose (predicted) box is ``box`` and whose velocity is
        ``velocity`` (pixels per frame): shorter at the rim, shortest heading out there."""
        cfg = self.config
        m = cfg.motion
        dx, dy = box[0] - m.centre[0], box[1] - m.centre[1]
        dist = max(float(np.hypot(dx, dy)), 1e-6)
        if dist / max(m.radius, 1e-6) <= cfg.rim_radius:
            return cfg.max_lost
        outward = (velocity[0] * dx + velocity[1] * dy) / dist
        if cfg.exit_max_lost is not None and outward >= cfg.exit_speed * m.radius:
            return cfg.exit_max_lost
        return cfg.rim_max_lost

    def _confirms(self, track: Track) -> bool:
        """Whether a tentative ``track`` has earned an id: ``confirm_hits`` matches, and a mean score
        of ``confirm_score`` or ``confirm_travel`` of travel."""
        cfg = self.config
        if track.hits < cfg.confirm_hits:
            return False
        travel = cfg.confirm_travel * cfg.motion.radius
        return track.mean_score >= cfg.confirm_score or track.travel >= travel

    # -- the frame step -----------------------------------------------------------------------------
    def update(
        self,
        boxes: Array | torch.Tensor,
        scores: Array | torch.Tensor,
        descriptors: Array | None = None,
    ) -> TrackResult:
        """Associate one frame's detections with the tracks.

        Args:
            boxes: ``[N, 5]`` boxes ``[cx, cy, w, h, degrees clockwise]``, pixels.
            scores: ``[N]`` detection scores in ``[0, 1]``.
            descriptors: ``[N, D]`` colour descriptors of the boxes
                (``models.track.appearance.box_colours``), or None: motion only. They enter the cost
                when ``config.appearance_weight`` is above 0.

        Returns:
            The confirmed track id of each box and the confirmed tracks (see ``TrackResult``).
        """
        cfg = self.config
        boxes = np.asarray(
            boxes.detach().cpu() if isinstance(boxes, torch.Tensor) else boxes, dtype=np.float64
        )
        scores = np.asarray(
            scores.detach().cpu() if isinstance(scores, torch.Tensor) else scores, dtype=np.float64
        )
        boxes = boxes.reshape(-1, BOX_DIM)
        scores = scores.reshape(-1)
        if len(boxes) != len(scores):
            raise ValueError(f"{len(boxes)} boxes but {len(scores)} scores")
        desc = None
        if descriptors is not None and len(boxes):
            desc = np.asarray(descriptors, dtype=np.float64)
            if desc.ndim != 2 or len(desc) != len(boxes):
                raise ValueError(f"{len(boxes)} boxes but descriptors of shape {desc.shape}")
        mixed = self._mixed(boxes, scores) if desc is not None else None
        self.frame += 1
        n = len(boxes)
        track_ids = np.zeros(n, dtype=np.int64)

        # predict every track one frame on; the box turns with its centre's polar angle
        pred = np.zeros((len(self.tracks), BOX_DIM))
        std = np.zeros(len(self.tracks))
        if self.tracks:
            old_xy = self._mean[:, :2].copy()
            self._mean, self._cov = cfg.motion.predict(self._mean, self._cov)
            pred = np.stack([t.box for t in self.tracks]).copy()
            pred[:, :2] = self._mean[:, :2]
            m = cfg.motion
            r = np.hypot(old_xy[:, 0] - m.centre[0], old_xy[:, 1] - m.centre[1])
            weight = np.clip(r / (0.15 * m.radius), 0.0, 1.0)  # the polar angle is unstable at the centre
            pred[:, 4] += weight * m.turn(old_xy, self._mean[:, :2])
            std = m.position_std(self._cov)

        high = np.flatnonzero(scores >= cfg.high_score)
        low = np.flatnonzero((scores >= cfg.low_score) & (scores < cfg.high_score))
        confirmed = np.array([i for i, t in enumerate(self.tracks) if t.confirmed], dtype=np.int64)
        tentative = np.array([i for i, t in enumerate(self.tracks) if not t.confirmed], dtype=np.int64)
        matches: list[tuple[int, int]] = []  # (track index, detection index)

        # stage 1: confident boxes against confirmed tracks
        pairs = self._assign(self._cost(confirmed, pred, boxes, high, std, desc, mixed), cfg.max_cost)
        matches += [(int(confirmed[r]), int(high[c])) for r, c in pairs]
        taken = np.zeros(len(self.tracks), dtype=bool)  # tracks matched so far
        used = np.zeros(n, dtype=bool)  # detections matched so far
        for t, d in matches:
            taken[t], used[d] = True, True
        # stage 2: low-score boxes against confirmed tracks left over that were seen last frame
        rest = confirmed[~taken[confirmed]] if len(confirmed) else confirmed
        rest = np.array([i for i in rest.tolist() if self.tracks[i].lost == 0], dtype=np.int64)
        pairs = self._assign(self._cost(rest, pred, boxes, low, std, desc, mixed), cfg.low_max_cost)
        stage2 = [(int(rest[r]), int(low[c])) for r, c in pairs]
        matches += stage2
        for t, d in stage2:
            taken[t], used[d] = True, True
        # stage 3: boxes left over against tentative tracks
        t_score = cfg.high_score if cfg.tentative_score is None else cfg.tentative_score
        cand = np.flatnonzero(~used & (scores >= t_score))
        pairs = self._assign(self._cost(tentative, pred, boxes, cand, std, desc, mixed), cfg.max_cost)
        stage3 = [(int(tentative[r]), int(cand[c])) for r, c in pairs]
        matches += stage3
        for t, d in stage3:
            taken[t], used[d] = True, True

        # update matched tracks (the arithmetic for all of them at once)
        if matches:
            ti = np.array([t for t, _ in matches])
            di = np.array([d for _, d in matches])
            mean, cov = cfg.motion.update(self._mean[ti], self._cov[ti], boxes[di, :2])
            self._mean[ti], self._cov[ti] = mean, cov
            a = cfg.size_smoothing
            matched = [self.tracks[t] for t in ti.tolist()]
            new_boxes = boxes[di].copy()
            new_boxes[:, :2] = mean[:, :2]
            new_boxes[:, 2:4] = a * boxes[di, 2:4] + (1 - a) * np.stack([t.box for t in matched])[:, 2:4]
            origins = np.array([t.origin for t in matched], dtype=np.float64)
            dist = np.hypot(boxes[di, 0] - origins[:, 0], boxes[di, 1] - origins[:, 1]).tolist()
            new_scores = scores[di].tolist()
            # the boxes whose colours go into their tracks' averages: not those overlapping another box
            refresh = np.ones(len(di), bool) if mixed is None else ~mixed[di]
            for k, track in enumerate(matched):
                d = int(di[k])
                track.box, track.score = new_boxes[k].copy(), new_scores[k]
                track.hits += 1
                track.lost = 0
                track.score_sum = (track.score_sum or 0.0) + new_scores[k]
                track.travel = max(track.travel, dist[k])
                if desc is not None and refresh[k]:
                    f = desc[d]
                    track.feature = (
                        f.copy()
                        if track.feature is None
                        else track.feature + (cfg.appearance_smoothing * (f - track.feature))
                    )
                if not track.confirmed and self._confirms(track):
                    track.confirmed = True
                    track.track_id = self._next_id
                    self._next_id += 1
                if track.confirmed:
                    track_ids[d] = track.track_id
        # age unmatched tracks; drop tentative ones at once and confirmed ones after max_lost
        keep: list[int] = []
        for i, track in enumerate(self.tracks):
            track.age += 1
            if not taken[i]:
                track.lost += 1
                track.box = pred[i].copy()
                if not track.confirmed or track.lost > self._max_lost(track.box, self._mean[i, 2:]):
                    continue
            keep.append(i)
        self.tracks = [self.tracks[i] for i in keep]
        self._mean, self._cov = self._mean[keep], self._cov[keep]

        # births
        born = np.flatnonzero(~used & (scores >= cfg.birth_score))
        if len(born):
            mean, cov = cfg.motion.initiate(boxes[born, :2])
            self._mean = np.concatenate([self._mean, mean])
            self._cov = np.concatenate([self._cov, cov])
            for d in born.tolist():
                track = Track(0, boxes[d].copy(), float(scores[d]))
                if desc is not None:
                    track.feature = desc[d].copy()
                if cfg.confirm_hits <= 1 or (
                    cfg.first_frame_confirms and self.frame == 0 and scores[d] >= cfg.confirm_score
                ):
                    track.confirmed = True
                    track.track_id = self._next_id
                    self._next_id += 1
                    track_ids[d] = track.track_id
                self.tracks.append(track)

        visible = sorted((t for t in self.tracks if t.confirmed and t.lost == 0), key=lambda t: t.track_id)
        lost = sorted((t for t in self.tracks if t.confirmed and t.lost > 0), key=lambda t: t.track_id)
        return TrackResult(track_ids, visible, lost, self.frame)


def tracker_thresholds(count_threshold: float) -> dict[str, float]:
    """Tracker score settings for a detector whose counting threshold is ``count_threshold``.

    Boxes 0.25 above the counting threshold are the confident ones (``high_score``, at most 0.9);
    boxes down to a third of the counting threshold (at least 0.05) may only extend confirmed tracks
    (``low_score``: run the detector at that threshold to get them). Boxes 0.1 above the counting
    threshold start tentative tracks (``birth_score``) and boxes at the counting threshold extend
    them (``tentative_score``); a tentative track gets its id once its boxes' mean score reaches
    ``high_score`` (``confirm_score``) or it has moved a fifteenth of the image radius
    (``confirm_travel``, 20 px at 608 x 608).

    Chosen on rendered development clips (seeds 8001-8004) with the shipped weights (counting
    threshold 0.2): starting tracks at 0.45 rather than 0.2 raised IDF1 from 0.55 to 0.78 on clip
    8001 (persistent false boxes mostly score low); starting them at 0.3 and confirming by mean score
    or travel raised the four clips' mean MOTA from 0.627 to 0.685 and IDF1 from 0.682 to 0.727.
    """
    count = float(count_threshold)
    high = min(0.9, max(count, count + 0.25))
    return {
        "high_score": high,
        "low_score": max(0.05, min(high, count / 3.0)),
        "birth_score": min(high, count + 0.1),
        "tentative_score": min(high, count),
        "confirm_score": high,
        "confirm_travel": 1.0 / 15.0,
    }
