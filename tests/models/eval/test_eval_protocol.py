"""Hand-worked cases of the CEPDOF/COCO protocol, each also checked against the pycocotools oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from eval_support import coco_oracle, dets, make_dataset, oracle_ap

from models.errors import DataError
from models.eval import evaluate

A = [100.0, 100.0, 40.0, 80.0, 30.0]
B = [300.0, 300.0, 40.0, 80.0, -60.0]
FAR = [800.0, 800.0, 40.0, 80.0, 0.0]


def _check_oracle(gt, detections, result) -> None:
    ap, ap50, ap75 = oracle_ap(coco_oracle(gt, detections))
    assert result.ap == pytest.approx(ap, abs=1e-9)
    assert result.ap50 == pytest.approx(ap50, abs=1e-9)
    assert result.ap75 == pytest.approx(ap75, abs=1e-9)


def test_one_perfect_detection_scores_one() -> None:
    gt = make_dataset({"a": [A]})
    dt = dets(("a", A, 0.9))
    r = evaluate(gt, dt)
    # COCO's precision is tp / (tp + fp + eps): "1" is 1 - 2e-16, in the oracle too
    assert (r.ap, r.ap50, r.ap75) == pytest.approx((1.0, 1.0, 1.0), abs=1e-12)
    assert (r.precision, r.recall, r.f1) == (1.0, 1.0, 1.0)
    assert (r.count_mae, r.count_exact) == (0.0, 1.0)
    _check_oracle(gt, dt, r)


def test_a_false_positive_above_the_true_positive_halves_precision() -> None:
    gt = make_dataset({"a": [A]})
    dt = dets(("a", FAR, 0.9), ("a", A, 0.8))
    r = evaluate(gt, dt)
    assert r.ap == pytest.approx(0.5)
    assert (r.tp, r.fp, r.fn) == (1, 1, 0)
    assert r.count_bias == 1.0
    _check_oracle(gt, dt, r)


def test_a_false_positive_below_the_true_positive_costs_nothing() -> None:
    gt = make_dataset({"a": [A]})
    r = evaluate(gt, dets(("a", A, 0.9), ("a", FAR, 0.8)))
    assert r.ap == pytest.approx(1.0)
    assert r.precision == 0.5


def test_a_missed_ground_truth_caps_recall_at_one_half() -> None:
    gt = make_dataset({"a": [A, B]})
    dt = dets(("a", A, 0.9))
    r = evaluate(gt, dt)
    assert r.ap == pytest.approx(51 / 101)  # precision 1 up to recall 0.50, 0 beyond
    assert (r.recall, r.fn) == (0.5, 1)
    _check_oracle(gt, dt, r)


def test_iou_thresholds_split_a_shifted_detection() -> None:
    upright = [100.0, 100.0, 40.0, 80.0, 0.0]
    gt = make_dataset({"a": [upright]})
    shifted = [100.0, 100.0 + 80 * 0.2, 40.0, 80.0, 0.0]  # IoU = 0.8 / 1.2 = 0.667
    r = evaluate(gt, dets(("a", shifted, 0.9)))
    assert r.ap50 == pytest.approx(1.0) and r.ap75 == 0.0
    assert r.ap == pytest.approx(4 / 10)  # thresholds 0.50, 0.55, 0.60, 0.65 match


def test_crowd_region_absorbs_any_number_of_detections() -> None:
    crowd = ([500.0, 500.0, 300.0, 300.0, 0.0], {"iscrowd": True})
    gt = make_dataset({"a": [A, crowd]})
    inside1, inside2 = [450.0, 450.0, 40.0, 80.0, 20.0], [560.0, 540.0, 40.0, 80.0, -45.0]
    dt = dets(("a", inside1, 0.95), ("a", inside2, 0.9), ("a", A, 0.5))
    r = evaluate(gt, dt)
    assert r.ap == pytest.approx(1.0)  # intersection / area(det) = 1: neither TP nor FP
    assert (r.tp, r.fp, r.fn, r.gt_ignored) == (1, 0, 0, 1)
    assert r.per_image[0].gt_count == 1
    _check_oracle(gt, dt, r)
    plain = evaluate(make_dataset({"a": [A, crowd[0]]}), dt)
    assert plain.ap is not None and plain.ap < 0.9


def test_ignored_person_is_matched_once_and_never_missed() -> None:
    ignored = (B, {"ignore": True})
    gt = make_dataset({"a": [A, ignored]})
    dt = dets(("a", B, 0.9), ("a", B, 0.8), ("a", A, 0.5))
    r = evaluate(gt, dt)
    # .9 matches the ignored gt (not counted), .8 finds it taken: FP above the TP
    assert r.ap == pytest.approx(0.5)
    assert (r.tp, r.fp, r.fn) == (1, 1, 0)
    _check_oracle(gt, dt, r)


def test_a_regular_match_wins_over_a_better_ignored_one() -> None:
    ignored = ([100.0, 105.0, 40.0, 80.0, 0.0], {"ignore": True})  # IoU 78 / 82 with the detection
    gt = make_dataset({"a": [ignored, [100.0, 130.0, 40.0, 80.0, 0.0]]})  # IoU 57 / 103
    dt = dets(("a", [100.0, 107.0, 40.0, 80.0, 0.0], 0.9))
    r = evaluate(gt, dt)
    assert r.ap50 == pytest.approx(1.0) and r.tp == 1
    _check_oracle(gt, dt, r)


def test_only_the_100_best_detections_per_image_count() -> None:
    gt = make_dataset({"a": [A]})
    fps = [("a", [900.0 - 5 * k, 900.0, 4.0, 4.0, 0.0], 0.99 - k * 1e-4) for k in range(100)]
    dt = dets(*fps, ("a", A, 0.5))
    assert evaluate(gt, dt).ap == 0.0
    assert evaluate(gt, dt, max_dets=101).ap == pytest.approx(1 / 101, rel=1e-6)
    _check_oracle(gt, dt, evaluate(gt, dt))


@pytest.mark.parametrize("ids", [("a", "b"), (1, 2), ("x", 7)])
def test_string_and_integer_image_ids(ids: tuple) -> None:
    i, j = ids
    gt = make_dataset({i: [A], j: [B, A]})
    dt = dets((i, A, 0.9), (j, B, 0.8), (j, FAR, 0.7))
    r = evaluate(gt, dt)
    assert r.ap == pytest.approx(
        evaluate(
            make_dataset({"a": [A], "b": [B, A]}), dets(("a", A, 0.9), ("b", B, 0.8), ("b", FAR, 0.7))
        ).ap
    )
    assert (r.tp, r.fp, r.fn, r.images) == (2, 1, 1, 2)


def test_detection_ids_match_by_printed_value_or_file_stem() -> None:
    gt = make_dataset({1: [A]})
    assert evaluate(gt, dets(("1", A, 0.9))).ap == pytest.approx(1.0)  # "1" -> 1, and the file stem is "1"


def test_a_detection_of_an_unknown_image_is_refused() -> None:
    gt = make_dataset({"a": [A]})
    with pytest.raises(DataError, match=r"dt.json: \[1\].image_id: 'zzz' is not an image"):
        evaluate(gt, dets(("a", A, 0.9), ("zzz", A, 0.9)), dt_source="dt.json")


def test_no_ground_truth_leaves_ap_undefined() -> None:
    r = evaluate(make_dataset({"a": []}), dets(("a", A, 0.9)))
    assert r.ap is None and r.recall is None and r.precision == 0.0
    assert r.count_mae == 1.0


def test_no_detections_scores_zero() -> None:
    r = evaluate(make_dataset({"a": [A]}), [])
    assert (r.ap, r.ap50, r.recall, r.precision) == (0.0, 0.0, 0.0, None)


def test_counting_metrics_use_the_confidence_threshold() -> None:
    gt = make_dataset({"a": [A, B], "b": [A], "c": [(B, {"ignore": True})]})
    dt = dets(("a", A, 0.9), ("a", B, 0.8), ("a", FAR, 0.6), ("a", FAR, 0.1), ("b", A, 0.2), ("c", B, 0.9))
    r = evaluate(gt, dt, conf=0.5)
    counts = {e.image_id: (e.gt_count, e.dt_count) for e in r.per_image}
    # c's detection matched the ignored gt: it counts on neither side, as in AP
    assert counts == {"a": (3 - 1, 3), "b": (1, 0), "c": (0, 0)}
    errors = np.array([1, -1, 0])
    assert r.count_mae == pytest.approx(2 / 3)
    assert r.count_rmse == pytest.approx(math.sqrt((errors**2).mean()))
    assert r.count_exact == pytest.approx(1 / 3) and r.count_bias == pytest.approx(0.0)
    assert (r.tp, r.fp, r.fn) == (2, 1, 1)
    assert r.f1 == pytest.approx(2 * 2 / (2 * 2 + 1 + 1))
    assert r.count_errors_at(0.5).tolist() == errors.tolist()
    assert r.count_errors_at(0.15).tolist() == [1, 0, 0]  # b's 0.2 box now counts; a's 0.1 one not yet


def test_a_detection_beside_an_ignored_box_still_counts() -> None:
    gt = make_dataset({"a": [A, (B, {"ignore": True})]})
    r = evaluate(gt, dets(("a", A, 0.9), ("a", B, 0.8), ("a", FAR, 0.7)), conf=0.5)
    assert (r.per_image[0].gt_count, r.per_image[0].dt_count) == (1, 2)  # FAR is a false box


def test_the_pair_pre_filter_never_underestimates() -> None:
    from models.eval.evaluate import _overlap_upper_bound
    from models.eval.protocol import overlaps_pairs

    rng = np.random.default_rng(5)
    k = 4000
    a = np.column_stack([rng.uniform(0, 200, (k, 2)), rng.uniform(1, 80, (k, 2)), rng.uniform(-180, 180, k)])
    b = a + np.column_stack([rng.normal(0, 15, (k, 2)), rng.normal(0, 10, (k, 2)), rng.normal(0, 30, k)])
    b[:, 2:4] = np.abs(b[:, 2:4])
    crowd = rng.random(k) < 0.3
    exact = overlaps_pairs(a, b, crowd)
    bound = _overlap_upper_bound(a, b, crowd)
    assert (bound >= exact - 1e-9).all()
    assert (exact > 0.5).sum() > 100 and (bound < 0.5).sum() > 100  # both sides exercised


def test_cross_fitted_counts_take_each_half_at_the_other_halfs_threshold() -> None:
    from models.train.validate import cross_fitted_count_errors

    # four frames of one person; the detector's score for it is 0.9 on frames 0 and 2, 0.3 on 1 and 3
    gt = make_dataset({i: [A] for i in range(4)})
    r = evaluate(gt, dets(*((i, A, 0.9 if i % 2 == 0 else 0.3) for i in range(4))), conf=0.5)
    assert r.count_errors_at(0.5).tolist() == [0, -1, 0, -1]
    # frames 0 and 2 fit every threshold up to 0.9; frames 1 and 3 only those up to 0.3: each half is
    # counted at the lowest threshold the other half fits best (ties to the lower), which is 0.05
    errors = cross_fitted_count_errors(r, thresholds=(0.05, 0.5, 0.95))
    assert errors.tolist() == [0, 0, 0, 0]
    far = evaluate(
        gt, dets(*((i, A, 0.9 if i % 2 == 0 else 0.3) for i in range(4)), *((i, FAR, 0.6) for i in (1, 3)))
    )
    # frames 1 and 3 also have a false box at 0.6: they fit best at 0.95 (count 0, error -1) or 0.5
    # (count 1: the false box, error 0): 0.5; so frames 0 and 2 are counted at 0.5 (error 0), and
    # frames 0 and 2 fit best at 0.05 (error 0), at which frames 1 and 3 count 2 (error +1)
    assert cross_fitted_count_errors(far, thresholds=(0.05, 0.5, 0.95)).tolist() == [0, 1, 0, 1]
    # frames 0-1 and 2-3 as two bursts: each burst is counted at the threshold the other fits best,
    # so no frame's threshold comes from a frame of its own burst
    bursts = cross_fitted_count_errors(far, thresholds=(0.05, 0.5, 0.95), group=lambda image: int(image) // 2)
    assert bursts.tolist() == [0, 0, 0, 0]


def test_a_burst_frame_belongs_to_its_held_back_frame() -> None:
    from models.train.adapt import burst_of

    names = ("frame_00002", "frame_00002~-1", "frame_00002~+2", "cam-1", "cam-1~+1")
    assert [burst_of(n) for n in names] == ["frame_00002"] * 3 + ["cam-1"] * 2
