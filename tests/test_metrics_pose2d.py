"""2D pose metrics (MMPose PCK / AUC / EPE): hand-computed values, boundaries, edge cases, cross-check."""

import json
import math
import warnings

import numpy as np
import pytest

from handkit.metrics.pose2d import auc_2d, auc_threshold_grid, epe_2d, pck_2d, pose2d_metrics


def _offsets(offsets, gt_xy=(50.0, 60.0)):
    """(pred, gt) with pred = gt + offsets; offsets (N, J, 2) px."""
    offsets = np.asarray(offsets, dtype=np.float64)
    gt = np.broadcast_to(np.asarray(gt_xy), offsets.shape).copy()
    return gt + offsets, gt


# --- a straightforward re-derivation of MMPose's loops (keypoint_eval.py), for the cross-check ---


def _ref_distances(pred, gt, mask, norm_factor):
    """MMPose _calc_distances: (K, N) float32, -1 where not scored; norm_factor (N, 2)."""
    n, k, _ = pred.shape
    mask = mask.copy()
    norm_factor = norm_factor.copy()
    out = np.full((n, k), -1, dtype=np.float32)
    for i in range(n):
        if (norm_factor[i] == 0).any():
            continue
        for j in range(k):
            if mask[i, j]:
                v = (pred[i, j] - gt[i, j]) / norm_factor[i]  # per axis, in the fed precision
                out[i, j] = np.sqrt(np.sum(v * v))
    return out.T


def _ref_pck(pred, gt, mask, thr, norm_factor):
    accs = []
    for d in _ref_distances(pred, gt, mask, norm_factor):
        valid = d[d != -1]
        accs.append(np.sum(valid < thr) / valid.size if valid.size else -1.0)
    accs = np.array(accs)
    good = accs[accs >= 0]
    return accs, (good.mean() if good.size else float("nan")), good.size


def _ref_auc(pred, gt, mask, norm_factor, num_thrs):
    nor = np.tile([[norm_factor, norm_factor]], (pred.shape[0], 1))
    auc = 0.0
    for i in range(num_thrs):
        auc += 1.0 / num_thrs * _ref_pck(pred, gt, mask, 1.0 * i / num_thrs, nor)[1]
    return auc


def _ref_epe(pred, gt, mask):
    d = _ref_distances(pred, gt, mask, np.ones((pred.shape[0], 2), dtype=np.float32))  # as MMPose
    valid = d[d != -1]
    return valid.astype(np.float64).mean()


def _ref_bbox_norm(boxes):
    side = np.max(boxes[:, 2:] - boxes[:, :2], axis=1)
    return np.stack([side, side], axis=1)


# --- hand-computed values ---


def test_pck_hand_computed_joint_average_not_pooled():
    # instance 0: box 100 x 50 -> s = 100; instance 1: box 20 x 40 -> s = 40
    boxes = np.array([[0.0, 0.0, 100.0, 50.0], [10.0, 10.0, 30.0, 50.0]])
    pred, gt = _offsets(
        [
            [[3.0, 4.0], [15.0, 20.0], [0.0, 0.0]],  # d = 5 (0.05), 25 (0.25), invisible
            [[6.0, 8.0], [0.0, 4.0], [0.0, 0.0]],  # d = 10 (0.25), 4 (0.1, invisible), invisible
        ]
    )
    visible = np.array([[True, True, False], [True, False, False]])
    r = pck_2d(pred, gt, visible, boxes, thr=0.2)
    np.testing.assert_array_equal(r["per_joint"][:2], [0.5, 0.0])
    assert math.isnan(r["per_joint"][2])
    assert r["pck"] == 0.25  # mean of joints 0, 1; pooling would give 1/3
    assert (r["num_joints"], r["num_points"]) == (2, 3)


def test_pck_box_normaliser_is_longer_side_not_corner_or_diagonal():
    # box w = 40, h = 20 -> s = 40; 10 px off -> 0.25: wrong at 0.2. max(x2, y2) = 320 would say 0.03.
    boxes = np.array([[200.0, 300.0, 240.0, 320.0]])
    pred, gt = _offsets([[[6.0, 8.0]]])
    assert pck_2d(pred, gt, [[True]], boxes, thr=0.2)["pck"] == 0.0
    assert pck_2d(pred, gt, [[True]], boxes, thr=0.26)["pck"] == 1.0  # 0.25 < 0.26
    # the diagonal (44.7) would give 0.2236 < 0.24; the longer side gives 0.25
    assert pck_2d(pred, gt, [[True]], boxes, thr=0.24)["pck"] == 0.0


def test_auc_hand_computed():
    pred, gt = _offsets([[[0.0, 0.0], [9.0, 12.0]]])  # d = 0 and 15 px -> 0 and 0.5 of 30 px
    vis = np.ones((1, 2), bool)
    # T = 4: thresholds 0, .25, .5, .75; joint 0 right at .25/.5/.75, joint 1 (0.5, strict) at .75 only
    assert auc_2d(pred, gt, vis, 30.0, 4) == pytest.approx((0 + 0.5 + 0.5 + 1.0) / 4)
    # T = 20: joint 0 right at i >= 1 (19), joint 1 at i / 20 > 0.5 -> i = 11..19 (9)
    assert auc_2d(pred, gt, vis) == pytest.approx((19 + 9) / 2 / 20)


def test_auc_grid_and_perfect_prediction_quirk():
    np.testing.assert_array_equal(auc_threshold_grid(4), [0.0, 0.25, 0.5, 0.75])
    assert auc_threshold_grid(20)[-1] == 0.95 and auc_threshold_grid(20).size == 20
    pred, gt = _offsets(np.zeros((3, 21, 2)))
    # PCK(0) = 0 even for a perfect prediction (0 < 0 is false): MMPose's AUC tops out at (T-1)/T
    assert auc_2d(pred, gt, np.ones((3, 21), bool)) == pytest.approx(0.95)
    assert auc_2d(pred, gt, np.ones((3, 21), bool), num_thresholds=1) == 0.0


def test_epe_hand_computed_pooled():
    pred, gt = _offsets([[[3.0, 4.0], [18.0, 24.0]], [[6.0, 8.0], [500.0, 0.0]]])
    visible = np.array([[True, True], [True, False]])
    # joint 0: 5, 10; joint 1: 30 (the 500 px one is invisible). Pooled 45 / 3; per-joint would be 18.75
    assert epe_2d(pred, gt, visible) == pytest.approx(15.0)


# --- boundaries and invariances ---


def test_threshold_is_strict():
    boxes = np.array([[0.0, 0.0, 25.0, 10.0]])  # s = 25
    pred, gt = _offsets([[[3.0, 4.0]]])  # d = 5 = 0.2 * 25
    assert pck_2d(pred, gt, [[True]], boxes, thr=0.2)["pck"] == 0.0
    assert pck_2d(pred, gt, [[True]], boxes, thr=0.2000001)["pck"] == 1.0
    pred_in, _ = _offsets([[[3.0, 3.99]]])
    assert pck_2d(pred_in, gt, [[True]], boxes, thr=0.2)["pck"] == 1.0
    # AUC: 15 px of 30 px is exactly threshold 0.5 -> wrong there (see test_auc_hand_computed)


def test_exact_boundary_wrong_even_where_float64_rounds_below():
    # (7, 24) px of a 100 px box: exactly 0.25 in real numbers. A float64 norm of the normalised
    # offsets may land one ulp either side (it depends on the BLAS kernel and FMA use, so it is not
    # asserted here). MMPose stores float32 distances (-> 0.25) and compares in float32: wrong at
    # exactly the threshold. So do we, on every platform.
    pred, gt = _offsets([[[7.0, 24.0]]])
    boxes = np.array([[0.0, 0.0, 100.0, 100.0]])
    assert np.float32(np.linalg.norm(np.array([7.0, 24.0], np.float32) / np.float32(100.0))) == np.float32(0.25)
    assert pck_2d(pred, gt, [[True]], boxes, thr=0.25)["pck"] == 0.0


def test_invariances():
    rng = np.random.default_rng(3)
    n, j = 7, 21
    gt = rng.uniform(0, 400, (n, j, 2))
    pred = gt + rng.normal(scale=12.0, size=gt.shape)
    vis = rng.random((n, j)) > 0.2
    lo = gt.min(1) - 5
    boxes = np.concatenate([lo, lo + rng.uniform(40, 200, (n, 2))], axis=1)
    ref = pose2d_metrics(pred, gt, vis, boxes)
    # shift everything by a whole number of px (exact in float64)
    shift = np.array([64.0, -32.0])
    moved = pose2d_metrics(pred + shift, gt + shift, vis, boxes + np.tile(shift, 2))
    assert moved == ref
    # scale by 2 (exact): PCK unchanged, AUC unchanged with a doubled norm, EPE doubled
    s = pose2d_metrics(2 * pred, 2 * gt, vis, 2 * boxes, auc_norm_px=60.0)
    assert s["pck2d@0.2_bbox"] == ref["pck2d@0.2_bbox"]
    assert s["auc2d_0_60px"] == ref["auc2d_0_30px"]
    assert s["epe2d_px"] == pytest.approx(2 * ref["epe2d_px"], rel=1e-7)
    # instance order does not matter; joint order permutes the per-joint list only
    perm = rng.permutation(n)
    p = pose2d_metrics(pred[perm], gt[perm], vis[perm], boxes[perm])
    assert p["pck2d@0.2_bbox"] == pytest.approx(ref["pck2d@0.2_bbox"], abs=1e-15)
    assert p["pck2d_per_joint"] == ref["pck2d_per_joint"]
    jp = rng.permutation(j)
    q = pck_2d(pred[:, jp], gt[:, jp], vis[:, jp], boxes)
    np.testing.assert_array_equal(q["per_joint"], np.asarray(ref["pck2d_per_joint"], float)[jp])
    assert q["pck"] == pytest.approx(ref["pck2d@0.2_bbox"], abs=1e-15)


# --- edge cases ---


def test_no_visible_joint_is_nan_not_crash():
    pred, gt = _offsets(np.ones((2, 3, 2)))
    vis = np.zeros((2, 3), bool)
    boxes = np.full((2, 4), np.nan)  # boxes of instances without a visible joint are never used
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = pck_2d(pred, gt, vis, boxes)
        m = pose2d_metrics(pred, gt, vis, boxes)
        empty = pose2d_metrics(
            np.zeros((0, 21, 2)), np.zeros((0, 21, 2)), np.zeros((0, 21), bool), np.zeros((0, 4))
        )
    assert math.isnan(r["pck"]) and np.isnan(r["per_joint"]).all() and r["num_joints"] == 0
    for mm in (m, empty):
        assert (
            math.isnan(mm["pck2d@0.2_bbox"]) and math.isnan(mm["auc2d_0_30px"]) and math.isnan(mm["epe2d_px"])
        )
        assert mm["num_points"] == mm["num_samples"] == mm["num_pck_joints"] == 0
    assert m["pck2d_per_joint"] == [None, None, None]


def test_nonfinite_prediction_is_wrong_and_infinite():
    pred, gt = _offsets([[[0.0, 0.0], [1.0, 0.0]]])
    pred[0, 0, 1] = np.nan
    pred_inv = pred.copy()
    vis = np.ones((1, 2), bool)
    boxes = np.array([[0.0, 0.0, 100.0, 100.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = pose2d_metrics(pred, gt, vis, boxes)
    assert m["pck2d_per_joint"] == [0.0, 1.0] and m["pck2d@0.2_bbox"] == 0.5
    # joint 1 (1 px) right for i >= 1 of 20; the NaN joint never
    assert m["auc2d_0_30px"] == pytest.approx(19 / 20 / 2)
    assert m["epe2d_px"] == math.inf and m["num_nonfinite_pred"] == 1
    pred_inv[0, 0] = [np.inf, -np.inf]
    assert epe_2d(pred_inv, gt, vis) == math.inf
    # a NaN prediction at an invisible joint is ignored
    assert epe_2d(pred, gt, [[False, True]]) == pytest.approx(1.0)


def test_zero_size_box_instance_not_scored_by_pck_only():
    boxes = np.array([[0.0, 0.0, 100.0, 100.0], [5.0, 5.0, 5.0, 5.0]])
    pred, gt = _offsets([[[1.0, 0.0]], [[2.0, 0.0]]])
    vis = np.ones((2, 1), bool)
    r = pck_2d(pred, gt, vis, boxes)
    assert (r["pck"], r["num_points"]) == (1.0, 1)
    m = pose2d_metrics(pred, gt, vis, boxes)
    assert (m["num_points"], m["num_pck_points"]) == (2, 1)
    assert m["epe2d_px"] == pytest.approx(1.5)
    # a 0 x 10 box is not degenerate: s = max(0, 10) = 10
    assert pck_2d(pred[:1], gt[:1], vis[:1], np.array([[0.0, 0.0, 0.0, 10.0]]), thr=0.11)["pck"] == 1.0


def test_shape_and_value_errors_name_the_argument():
    pred, gt = _offsets(np.zeros((2, 3, 2)))
    vis = np.ones((2, 3), bool)
    boxes = np.tile([0.0, 0.0, 10.0, 10.0], (2, 1))
    with pytest.raises(ValueError, match="pred"):
        pck_2d(pred[..., :1], gt, vis, boxes)
    with pytest.raises(ValueError, match="pred"):
        epe_2d(pred[0], gt[0], vis[0])
    with pytest.raises(ValueError, match="gt"):
        auc_2d(pred, gt[:, :2], vis)
    with pytest.raises(ValueError, match="visible"):
        epe_2d(pred, gt, vis[:, :2])
    with pytest.raises(ValueError, match="boxes"):
        pck_2d(pred, gt, vis, boxes[:, :2])
    with pytest.raises(ValueError, match="boxes"):
        pck_2d(pred, gt, vis, boxes[:1])
    with pytest.raises(ValueError, match="boxes"):
        pck_2d(pred, gt, vis, np.array([[0.0, 0.0, 10.0, 10.0], [10.0, 0.0, 0.0, 10.0]]))  # inverted
    with pytest.raises(ValueError, match="boxes"):
        pck_2d(pred, gt, vis, np.array([[0.0, 0.0, 10.0, 10.0], [0.0, 0.0, np.nan, 10.0]]))
    bad_gt = gt.copy()
    bad_gt[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="gt"):
        epe_2d(pred, bad_gt, vis)
    vis_ok = vis.copy()
    vis_ok[1, 2] = False
    assert epe_2d(pred, bad_gt, vis_ok) == 0.0  # non-finite gt at an invisible joint is fine
    for kwargs in ({"thr": 0.0}, {"thr": -0.1}, {"thr": float("nan")}, {"thr": True}):
        with pytest.raises(ValueError, match="thr"):
            pck_2d(pred, gt, vis, boxes, **kwargs)
    for kwargs in ({"norm_factor": 0.0}, {"norm_factor": float("inf")}):
        with pytest.raises(ValueError, match="norm_factor"):
            auc_2d(pred, gt, vis, **kwargs)
    for kwargs in ({"num_thresholds": 0}, {"num_thresholds": 2.5}, {"num_thresholds": True}):
        with pytest.raises(ValueError, match="num_thresholds"):
            auc_2d(pred, gt, vis, **kwargs)
    with pytest.raises(ValueError, match="pck_thr"):
        pose2d_metrics(pred, gt, vis, boxes, pck_thr=0)
    with pytest.raises(ValueError, match="auc_norm_px"):
        pose2d_metrics(pred, gt, vis, boxes, auc_norm_px=-30)


def test_visible_accepts_numbers_like_mmpose():
    pred, gt = _offsets([[[1.0, 0.0], [100.0, 0.0]]])
    assert epe_2d(pred, gt, np.array([[1.0, 0.0]])) == 1.0
    assert epe_2d(pred, gt, np.array([[2, 0]])) == 1.0
    with pytest.raises(ValueError, match="visible"):
        epe_2d(pred, gt, np.array([[np.nan, 1.0]]))


def test_pose2d_metrics_keys_and_protocol_are_json():
    rng = np.random.default_rng(1)
    gt = rng.uniform(0, 200, (4, 21, 2))
    pred = gt + rng.normal(scale=5.0, size=gt.shape)
    boxes = np.concatenate([gt.min(1), gt.max(1)], axis=1)
    m = pose2d_metrics(
        pred, gt, np.ones((4, 21), bool), boxes, pck_thr=0.1, auc_norm_px=20.0, auc_thresholds=10
    )
    assert {"pck2d@0.1_bbox", "auc2d_0_20px", "epe2d_px", "pck2d_per_joint"} <= set(m)
    assert m["protocol"]["pck"]["normaliser"] == "bbox_max_side" and m["protocol"]["pck"]["thr"] == 0.1
    assert m["protocol"]["auc"]["norm_factor_px"] == 20.0 and m["protocol"]["auc"]["num_thresholds"] == 10
    assert json.loads(json.dumps(m, allow_nan=False)) == m
    default = pose2d_metrics(pred, gt, np.ones((4, 21), bool), boxes)
    assert {"pck2d@0.2_bbox", "auc2d_0_30px"} <= set(default)


# --- cross-check against the MMPose loops re-derived above ---


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_mmpose_rederivation(seed, dtype):
    rng = np.random.default_rng(seed)
    n, j = 40, 21
    gt = rng.uniform(0, 640, (n, j, 2))
    if seed == 2:  # whole-px offsets that land exactly on thresholds (3-4-5, 7-24-25, 9-12-15 triangles)
        legs = np.array([[3.0, 4.0], [7.0, 24.0], [9.0, 12.0], [0.0, 6.0], [1.5, 2.0]])
        off = legs[rng.integers(0, len(legs), (n, j))] * rng.choice([-1.0, 1.0], (n, j, 2))
        gt = np.round(gt)
        side = rng.choice([25.0, 50.0, 100.0, 30.0, 75.0], n)
    else:
        off = rng.normal(scale=rng.uniform(2, 40), size=(n, j, 2))
        side = rng.uniform(20, 300, n)
    pred = (gt + off).astype(dtype)
    gt = gt.astype(dtype)
    vis = rng.random((n, j)) > 0.25
    vis[:, 3] = False  # a joint never visible
    vis[5] = False  # an instance without visible joints
    x1y1 = gt.min(1).astype(np.float64) - rng.uniform(0, 10, (n, 2))
    wh = np.stack([side, side * rng.uniform(0.3, 1.0, n)], axis=1)[:, rng.permutation(2)]
    boxes = np.concatenate([x1y1, x1y1 + wh], axis=1).astype(dtype)
    boxes[7, 2:] = boxes[7, :2]  # a zero-size box: MMPose drops the instance from PCK
    for thr in (0.05, 0.1, 0.2, 0.25, 0.5):
        mine = pck_2d(pred, gt, vis, boxes, thr=thr)
        acc, avg, cnt = _ref_pck(pred, gt, vis, thr, _ref_bbox_norm(boxes))
        np.testing.assert_array_equal(mine["per_joint"], np.where(acc < 0, np.nan, acc))
        assert mine["pck"] == avg and mine["num_joints"] == cnt
    for norm, t in ((30.0, 20), (20.0, 7), (50.0, 100)):
        assert auc_2d(pred, gt, vis, norm, t) == _ref_auc(pred, gt, vis, norm, t)
    assert epe_2d(pred, gt, vis) == pytest.approx(_ref_epe(pred, gt, vis), rel=1e-12)
