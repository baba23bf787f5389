"""Detection metrics on hand-made predictions with known AP (COCO via faster_coco_eval, VOC)."""

import numpy as np
import pytest

from handkit.metrics.detection import DetectionEvaluator, box_iou, voc_ap_all_point, voc_detection_ap

L, R, U = 0, 1, -1
BIG_A = [10, 10, 50, 50]  # 40 x 40 = 1600 px² > 1500
BIG_B = [100, 10, 140, 50]
BIG_C = [10, 100, 50, 140]
SMALL = [200, 200, 230, 230]  # 30 x 30 = 900 px²
FAR = [300, 300, 340, 340]  # overlaps nothing

# TP, FP, TP over 2 hands: recall .5 .5 1, precision 1 .5 2/3.
# COCO 101-point: recall 0..0.50 at precision 1 (51 points), 0.51..1 at 2/3 (50 points).
HALF_WRONG_COCO = (51 + 50 * 2 / 3) / 101
HALF_WRONG_VOC = 0.5 * 1 + 0.5 * 2 / 3


def _evaluate(images, **kwargs):
    ev = DetectionEvaluator(**kwargs)
    for im in images:
        ev.update(*im)
    return ev.compute()


def _image(preds, gts, ignore=None):
    pb = np.array([p[0] for p in preds], float).reshape(-1, 4)
    sc = np.array([p[1] for p in preds], float)
    ps = np.array([p[2] for p in preds], int)
    gb = np.array([g[0] for g in gts], float).reshape(-1, 4)
    gs = np.array([g[1] for g in gts], int)
    return pb, sc, ps, gb, gs, ignore


def test_voc_ap_all_point_hand_computed():
    assert voc_ap_all_point(np.array([0.5, 0.5, 1.0]), np.array([1.0, 0.5, 2 / 3])) == pytest.approx(
        HALF_WRONG_VOC
    )
    # precision raised to the best later value: (0.25, 1) (0.25, .5) (0.5, 2/3) -> .25 * 1 + .25 * 2/3
    assert voc_ap_all_point(np.array([0.25, 0.25, 0.5]), np.array([1.0, 0.5, 2 / 3])) == pytest.approx(
        0.25 + 0.25 * 2 / 3
    )
    assert voc_ap_all_point(np.array([]), np.array([])) == 0.0
    np.testing.assert_allclose(
        box_iou(np.array([[0, 0, 2, 2.0]]), np.array([[1, 0, 3, 2.0], [5, 5, 6, 6]])), [[1 / 3, 0]]
    )


def test_voc_difficult_and_duplicates():
    gt = np.array([BIG_A, SMALL], float)
    preds = np.array([SMALL, BIG_A, BIG_A], float)  # difficult hit (ignored), TP, duplicate (FP)
    ap = voc_detection_ap([(preds, np.array([0.9, 0.8, 0.7]), gt, np.array([False, True]))])
    assert ap == pytest.approx(1.0)  # recall 1 reached at precision 1 before the duplicate
    ap = voc_detection_ap([(preds, np.array([0.9, 0.8, 0.95]), gt, np.array([False, False]))])
    # TP(A .95), TP(small .9), FP(A duplicate .8): AP 1
    assert ap == pytest.approx(1.0)
    ap = voc_detection_ap([(preds, np.array([0.7, 0.8, 0.9]), gt, np.array([False, False]))])
    # TP(A .9), FP(duplicate .8), TP(small .7): the half-wrong curve
    assert ap == pytest.approx(HALF_WRONG_VOC)


def test_perfect_predictions_give_one():
    img = _image([(BIG_A, 0.9, L), (BIG_B, 0.8, R)], [(BIG_A, L), (BIG_B, R)])
    m = _evaluate([img, _image([(BIG_C, 0.7, R)], [(BIG_C, R)])])
    assert m["protocol"] == "coco" and m["num_images"] == 2 and m["num_gt"] == 3
    for k in (
        "hand_ap",
        "hand_ap50",
        "hand_ap75",
        "left_ap",
        "left_ap50",
        "right_ap",
        "right_ap50",
        "hand_voc_ap50",
    ):
        assert m[k] == pytest.approx(1.0), k


def test_half_wrong_known_value():
    img = _image([(BIG_A, 0.9, L), (FAR, 0.8, L), (BIG_B, 0.7, L)], [(BIG_A, L), (BIG_B, L)])
    m = _evaluate([img])
    for k in ("hand_ap", "hand_ap50", "hand_ap75", "left_ap", "left_ap50"):
        assert m[k] == pytest.approx(HALF_WRONG_COCO, abs=1e-6), k
    assert m["hand_voc_ap50"] == pytest.approx(HALF_WRONG_VOC)
    assert np.isnan(m["right_ap"]) and np.isnan(m["right_ap50"])  # no right hands at all


def test_oxford_small_hands_ignored():
    images = [
        _image(
            [(SMALL, 0.9, L), (BIG_A, 0.8, L)], [(BIG_A, L), (SMALL, R)]
        ),  # detected small hand scored first
        _image([(BIG_C, 0.85, R)], [(BIG_C, R), (SMALL, L)]),  # small hand missed
    ]
    coco = _evaluate(images)
    # all 4 hands count: TP TP TP, recall reaches .75 at precision 1 -> 76 of 101 recall points
    assert coco["hand_ap50"] == pytest.approx(76 / 101, abs=1e-6)
    assert coco["hand_voc_ap50"] == pytest.approx(0.75)
    oxford = _evaluate(images, protocol="oxford")
    # small hands ignored: the detection on one is neither TP nor FP (as FP it would halve the
    # precision at the first hit), the missed one is not a miss
    assert oxford["protocol"] == "oxford_gt_area>1500px2" and oxford["num_gt_ignored"] == 2
    for k in ("hand_ap", "hand_ap50", "hand_voc_ap50"):
        assert oxford[k] == pytest.approx(1.0), k
    # the same through explicit ignore flags under the coco protocol
    flagged = [im[:5] + (np.array([False, True]),) for im in images]
    assert _evaluate(flagged)["hand_ap50"] == pytest.approx(1.0)


def test_swapped_sides_drop_side_ap_not_hand_ap():
    gts = [(BIG_A, L), (BIG_B, R)]
    right = _evaluate([_image([(BIG_A, 0.9, L), (BIG_B, 0.8, R)], gts)])
    swapped = _evaluate([_image([(BIG_A, 0.9, R), (BIG_B, 0.8, L)], gts)])
    assert right["left_ap50"] == right["right_ap50"] == 1.0
    assert swapped["left_ap50"] == swapped["right_ap50"] == swapped["left_ap"] == swapped["right_ap"] == 0.0
    assert swapped["hand_ap"] == swapped["hand_ap50"] == swapped["hand_voc_ap50"] == pytest.approx(1.0)


def test_per_side_values_and_unknown_sides():
    img = _image(
        [(BIG_A, 0.9, L), (BIG_B, 0.9, R), (FAR, 0.8, R), (BIG_C, 0.7, R)],
        [(BIG_A, L), (BIG_B, R), (BIG_C, R)],
    )
    m = _evaluate([img])
    assert m["left_ap50"] == pytest.approx(1.0)
    assert m["right_ap50"] == pytest.approx(HALF_WRONG_COCO, abs=1e-6)
    # hand: TP TP FP TP over 3 -> recall 1/3 2/3 2/3 1: precision 1 up to recall .66 (67 points), then .75
    assert m["hand_ap50"] == pytest.approx((67 + 34 * 0.75) / 101, abs=1e-6)
    # a left detection on a hand of unknown side is not a false positive for "left"; the
    # unknown hand still counts for the hand AP; a detection of unknown side counts for hand only
    img = _image([(BIG_B, 0.9, L), (BIG_A, 0.8, L), (BIG_C, 0.7, U)], [(BIG_A, L), (BIG_B, U), (BIG_C, R)])
    m = _evaluate([img])
    assert m["left_ap50"] == pytest.approx(1.0)
    assert m["right_ap50"] == 0.0
    assert m["hand_ap50"] == pytest.approx(1.0)


def test_bad_input_raises():
    ev = DetectionEvaluator()
    with pytest.raises(ValueError, match="no images"):
        ev.compute()
    with pytest.raises(ValueError, match="pred_boxes must have shape"):
        ev.update(np.zeros((2, 3)), np.zeros(2), np.zeros(2), np.zeros((0, 4)), np.zeros(0))
    with pytest.raises(ValueError, match="differ in length"):
        ev.update(np.zeros((2, 4)), np.zeros(1), np.zeros(2), np.zeros((0, 4)), np.zeros(0))
    with pytest.raises(ValueError, match="gt_sides must be 0 left"):
        ev.update(np.zeros((0, 4)), np.zeros(0), np.zeros(0), np.zeros((1, 4)), np.array([2]))
    with pytest.raises(ValueError, match="protocol must be one of"):
        DetectionEvaluator("voc")
