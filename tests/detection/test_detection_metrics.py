"""Detection metrics on hand-made predictions with known AP (COCO via faster_coco_eval, VOC), and the COCO AP
against pycocotools' ``COCOeval`` as the reference where IoUs and recalls land exactly on COCO's thresholds."""

import contextlib
import io

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval, Params
from torchmetrics.detection import MeanAveragePrecision

from handkit.metrics.detection import (
    COCO_IOU_THRESHOLDS,
    COCO_REC_THRESHOLDS,
    OXFORD_SMALL_HAND_AREA,
    DetectionEvaluator,
    box_iou,
    voc_ap_all_point,
    voc_detection_ap,
)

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


# ---------------------------------------------------------------- COCO AP against pycocotools' COCOeval

# torchmetrics hands COCOeval's float64 stats back as float32 tensors, so agreement is up to float32 rounding
# (half an ulp, <= 3e-8 for an AP in [0, 1]); a threshold landing on the other side moves an AP by a whole
# recall point at one IoU threshold (precision / 1010; the smallest such shift in these tests is 2.5e-5), so
# 1e-7 tells the two apart.
AP_TOL = 1e-7
COCO_KEYS = ("hand_ap", "hand_ap50", "hand_ap75", "left_ap", "left_ap50", "right_ap", "right_ap50")
GT_100 = [0, 0, 100, 100]  # 100 x 100: a detection [0, 0, 100, h] has IoU 100 h / 10000, exact in float64


def _pycocotools_ap(images, protocol="coco", small_hand_area=OXFORD_SMALL_HAND_AREA) -> dict[str, float]:
    """The COCO keys of :meth:`DetectionEvaluator.compute` from pycocotools' ``COCOeval`` with its own default
    thresholds, the ground truth mapped as the module documents: ignored hands (``gt_ignore``, and under
    "oxford" area <= ``small_hand_area``) are ``iscrowd=1``; per side, a hand of unknown side is a crowd
    region of both sides and a detection of unknown side takes no part."""

    def xywh(b):
        return [float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1])]

    hand_gt, hand_dt, side_gt, side_dt = [], [], [], []
    for image_id, (pb, sc, ps, gb, gs, ign) in enumerate(images):
        ign = np.zeros(len(gb), bool) if ign is None else np.asarray(ign, bool)
        if protocol == "oxford":
            ign = ign | ((gb[:, 2:] - gb[:, :2]).prod(axis=1) <= small_hand_area)
        for box, side, ignored in zip(gb, gs, ign):
            bb = xywh(box)
            ann = {"image_id": image_id, "bbox": bb, "area": bb[2] * bb[3], "category_id": 0}
            hand_gt.append({**ann, "iscrowd": int(ignored)})
            for c in (0, 1) if side < 0 else (int(side),):
                side_gt.append({**ann, "category_id": c, "iscrowd": int(ignored or side < 0)})
        for box, score, side in zip(pb, sc, ps):
            det = {"image_id": image_id, "bbox": xywh(box), "score": float(score)}
            hand_dt.append({**det, "category_id": 0})
            if side >= 0:
                side_dt.append({**det, "category_id": int(side)})

    def stats(gt_anns, dt_anns, categories, cat_id=None, iou_thrs=None):
        dataset = {
            "images": [{"id": i} for i in range(len(images))],
            "categories": [{"id": c} for c in categories],
        }
        gt = COCO()
        gt.dataset = {**dataset, "annotations": [{**a, "id": k + 1} for k, a in enumerate(gt_anns)]}
        with contextlib.redirect_stdout(io.StringIO()):
            gt.createIndex()
            if dt_anns:
                dt = gt.loadRes(dt_anns)
            else:  # loadRes refuses an empty list
                dt = COCO()
                dt.dataset = {**dataset, "annotations": []}
                dt.createIndex()
            ev = COCOeval(gt, dt, "bbox")
            if cat_id is not None:
                ev.params.catIds = [cat_id]
            if iou_thrs is not None:
                ev.params.iouThrs = np.asarray(iou_thrs, np.float64)
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
        return ev.stats

    hand = stats(hand_gt, hand_dt, [0])
    ref = {"hand_ap": hand[0], "hand_ap50": hand[1], "hand_ap75": hand[2]}
    for cat_id, name in ((0, "left"), (1, "right")):
        ref[f"{name}_ap"] = stats(side_gt, side_dt, [0, 1], cat_id)[0]
        ref[f"{name}_ap50"] = stats(side_gt, side_dt, [0, 1], cat_id, iou_thrs=[0.5])[0]
    return {k: float("nan") if v < 0 else float(v) for k, v in ref.items()}


def _assert_matches_pycocotools(images, **kwargs) -> dict:
    m = _evaluate(images, **kwargs)
    ref = _pycocotools_ap(images, **kwargs)
    for k in COCO_KEYS:
        if np.isnan(ref[k]):
            assert np.isnan(m[k]), (k, m[k])
        else:
            assert m[k] == pytest.approx(ref[k], abs=AP_TOL, rel=0), (k, m[k], ref[k])
    return m


def test_coco_thresholds_are_pycocotools_float64_thresholds():
    params = Params(iouType="bbox")
    assert np.asarray(COCO_IOU_THRESHOLDS).dtype == np.float64
    np.testing.assert_array_equal(np.asarray(COCO_IOU_THRESHOLDS), params.iouThrs)  # bit for bit
    np.testing.assert_array_equal(np.asarray(COCO_REC_THRESHOLDS), params.recThrs)
    assert COCO_IOU_THRESHOLDS[0] == 0.5 and COCO_IOU_THRESHOLDS[5] == 0.75  # AP50 / AP75 look-ups use ==
    # every COCO evaluator of the module runs on them (torchmetrics keeps the python floats as given)
    metrics = [v for v in vars(DetectionEvaluator()).values() if isinstance(v, MeanAveragePrecision)]
    assert len(metrics) >= 3
    for metric in metrics:
        assert metric.rec_thresholds == list(COCO_REC_THRESHOLDS)
        assert set(metric.iou_thresholds) <= set(COCO_IOU_THRESHOLDS)


@pytest.mark.parametrize("best_iou_first", [True, False])
def test_coco_ap_matches_pycocotools_with_ious_on_thresholds(best_iou_first):
    # one 100 x 100 hand per image, its detection [0, 0, 100, h] at IoU h / 100 = .50, .55, ..., .95; half
    # the images also get a false positive ranked in between
    images = []
    for k, h in enumerate(range(50, 100, 5)):
        det = np.array([[0, 0, 100, h]], float)
        iou = box_iou(det, np.array([GT_100], float))[0, 0]
        if k == 8:  # pycocotools' 0.8999999999999999: no box ratio lands on it, 0.9 is above
            assert iou == 0.9 > COCO_IOU_THRESHOLDS[k]
        else:
            assert iou == COCO_IOU_THRESHOLDS[k]
        score = 0.9 - 0.05 * k if best_iou_first else 0.4 + 0.05 * k
        preds = [(det[0], score, k % 2)] + ([(FAR, score - 0.01, k % 2)] if k % 2 else [])
        images.append(_image(preds, [(GT_100, k % 2)]))
    m = _assert_matches_pycocotools(images)
    assert 0 < m["hand_ap"] < m["hand_ap50"] <= 1 and not np.isnan(m["hand_ap75"])


@pytest.mark.parametrize("num_gt, num_found", [(20, 7), (20, 17), (25, 7), (25, 14), (100, 7), (100, 53)])
def test_coco_ap_matches_pycocotools_with_recall_on_thresholds(num_gt, num_found):
    # num_gt exact-box hands, 5 an image; the first num_found are found (recall num_found / num_gt lands on
    # a recall threshold), a false positive ranked after every third hit
    hands = [[150 * (j % 5), 0, 150 * (j % 5) + 100, 100] for j in range(num_gt)]
    images = []
    for first in range(0, num_gt, 5):
        preds = []
        for j in range(first, min(first + 5, num_found)):
            preds.append((hands[j], 1 - 0.005 * j, L))
            if j % 3 == 2:
                preds.append((FAR, 1 - 0.005 * j - 0.001, L))
        images.append(_image(preds, [(b, L) for b in hands[first : first + 5]]))
    m = _assert_matches_pycocotools(images)
    assert m["num_gt"] == num_gt and np.isnan(m["right_ap"])


def test_side_ap_matches_pycocotools_with_ious_and_recall_on_thresholds():
    # 4 images of 10 hands (20 left, 20 right: side recalls on multiples of .05) and one hand of unknown side;
    # detections at IoU .50 ... .95, some missed, some of the wrong side, one of unknown side, a left one on
    # the hand of unknown side (a crowd region per side, so not a false positive of "left")
    images = []
    for i in range(4):
        gts, preds = [], []
        for j in range(10):
            n = 10 * i + j
            box = [150 * j, 0, 150 * j + 100, 100]
            side = L if n % 2 == 0 else R
            gts.append((box, side))
            if n % 7 == 3:
                continue  # missed
            det_side = 1 - side if n % 11 == 5 else U if n % 13 == 6 else side
            preds.append(([box[0], 0, box[0] + 100, 50 + 5 * (n % 10)], 1 - 0.01 * n, det_side))
        unknown_box = [0, 300, 100, 400]
        gts.append((unknown_box, U))
        preds.append(([0, 300, 100, 300 + 50 + 5 * i], 0.995 - 0.2 * i, L))
        images.append(_image(preds, gts))
    m = _assert_matches_pycocotools(images)
    assert all(0 < m[k] < 1 for k in ("left_ap", "left_ap50", "right_ap", "right_ap50"))


def test_oxford_ap_matches_pycocotools_with_crowd_overlap_on_thresholds():
    # big hands with detections at IoU .50 ... .95; small 30 x 30 hands (ignored under "oxford": crowd
    # regions, matched by area(det ∩ hand) / area(det)) with detections [x, y + 30 - p, x + 30, y + 30 + q]
    # of crowd overlap exactly p / (p + q) = .55, .60, ..., .95 (ratios of small integers)
    ratios = [(11, 9), (3, 2), (13, 7), (7, 3), (3, 1), (4, 1), (17, 3), (9, 1), (19, 1)]
    images = []
    for i, (p, q) in enumerate(ratios):
        big = [0, 0, 100, 100]
        small = [200, 200, 230, 230]
        edge = [300, 200, 330, 250]  # 30 x 50 = 1500 px²: still ignored (area <= 1500)
        small_det = [200, 230 - p, 230, 230 + q]
        overlap = (30.0 * p) / (30.0 * (p + q))  # as COCO computes it for a crowd region
        assert overlap == 0.9 > COCO_IOU_THRESHOLDS[8] if i == 7 else overlap == COCO_IOU_THRESHOLDS[i + 1]
        preds = [
            (small_det, 0.95 - 0.1 * i, L),  # ranked before the hit on the big hand
            ([0, 0, 100, 50 + 5 * ((i + 3) % 10)], 0.9 - 0.1 * i, R),
            (edge, 0.5 - 0.05 * i, R),
        ]
        images.append(_image(preds, [(big, R), (small, L), (edge, R)]))
    oxford = _assert_matches_pycocotools(images, protocol="oxford")
    assert oxford["num_gt_ignored"] == 2 * len(ratios)
    coco = _assert_matches_pycocotools(images)
    assert oxford["hand_ap"] != pytest.approx(coco["hand_ap"], abs=1e-3)
    # the same crowd regions through explicit ignore flags
    flagged = [im[:5] + (np.array([False, True, True]),) for im in images]
    _assert_matches_pycocotools(flagged)


@pytest.mark.parametrize("seed, protocol", [(0, "coco"), (1, "coco"), (2, "oxford")])
def test_coco_ap_matches_pycocotools_random_integer_boxes(seed, protocol):
    # integer boxes on a 5 px grid: IoUs and crowd overlaps often land exactly on thresholds
    rng = np.random.default_rng(seed)
    images = []
    for _ in range(30):
        n = int(rng.integers(0, 6))
        xy = rng.integers(0, 20, (n, 2)) * 20
        gb = np.concatenate([xy, xy + rng.integers(4, 16, (n, 2)) * 5], axis=1).astype(float)
        gs = rng.integers(-1, 2, n)
        found = rng.random(n) < 0.8
        pb = gb[found] + rng.integers(-2, 3, (int(found.sum()), 4)) * 5
        ps = np.where(rng.random(len(pb)) < 0.8, gs[found], rng.integers(-1, 2, len(pb)))
        num_fp = int(rng.integers(0, 3))
        fp_xy = rng.integers(0, 20, (num_fp, 2)) * 20
        pb = np.concatenate([pb, np.concatenate([fp_xy, fp_xy + 50], axis=1)]).astype(float)
        ps = np.concatenate([ps, rng.integers(-1, 2, num_fp)])
        sc = rng.permutation(len(pb)) / 64 + rng.random() / 128 + 0.1
        ign = rng.random(n) < 0.1
        images.append((pb, sc, ps, gb, gs, ign))
    _assert_matches_pycocotools(images, protocol=protocol)


def test_ranking_uses_float64_scores():
    # scores 2e-9 apart (one float32 value): the hit ranks first as in pycocotools, AP 1, not 0.5
    images = [_image([(FAR, 1 - 3e-9, L), (BIG_A, 1 - 1e-9, L)], [(BIG_A, L)])]
    m = _assert_matches_pycocotools(images)
    assert m["hand_ap"] == m["left_ap50"] == pytest.approx(1.0)
