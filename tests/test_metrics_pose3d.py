"""EvalUtil reproduction, alignments and the pose3d metrics dict."""

import json

import numpy as np
import pytest
from scipy.linalg import orthogonal_procrustes
from scipy.spatial.transform import Rotation

from handkit import alignment
from handkit.metrics import EvalUtil, align_prediction, pose3d_metrics


def _errors_along_z(errors_per_kp):
    """Feed-ready (gt, vis, pred) whose per-keypoint errors are the given lists (ragged -> vis)."""
    n = max(len(e) for e in errors_per_kp)
    k = len(errors_per_kp)
    gt = np.zeros((n, k, 3))
    vis = np.zeros((n, k), bool)
    for j, errs in enumerate(errors_per_kp):
        gt[: len(errs), j, 2] = errs
        vis[: len(errs), j] = True
    return gt, vis, np.zeros_like(gt)


def _reference_align_w_scale(mtx1, mtx2):
    """FreiHAND eval.py align_w_scale(gt, pred), verbatim logic."""
    t1, t2 = mtx1.mean(0), mtx2.mean(0)
    m1, m2 = mtx1 - t1, mtx2 - t2
    s1 = np.linalg.norm(m1) + 1e-8
    m1 /= s1
    s2 = np.linalg.norm(m2) + 1e-8
    m2 /= s2
    R, s = orthogonal_procrustes(m1, m2)
    return np.dot(m2, R.T) * s * s1 + t1, R


def _random_hand(rng, n=4):
    return rng.normal(scale=40.0, size=(n, 21, 3)) + np.array([0.0, 0.0, 500.0])


def test_worked_example_of_datasets_md():
    gt, vis, pred = _errors_along_z([[0.01, 0.03], [0.02]])
    ev = EvalUtil(num_kp=2)
    ev.feed(gt, vis, pred)
    m = ev.get_measures(0.0, 0.05, 20)
    assert m.mean_epe == pytest.approx(0.02)
    assert m.median_epe == pytest.approx(0.02)
    assert m.auc == pytest.approx(0.605263, abs=1e-6)
    assert ev.get_measures(0.02, 0.05, 15).auc == pytest.approx(0.919643, abs=1e-6)
    assert m.thresholds.shape == m.pck_curve.shape == (20,)


def test_threshold_is_inclusive():
    ev = EvalUtil(num_kp=1)
    ev.feed(np.array([[0.0, 0.0, 1.0]]), np.array([True]), np.zeros((1, 3)))
    m = ev.get_measures(0.0, 2.0, 3)  # thresholds 0, 1, 2
    np.testing.assert_array_equal(m.pck_curve, [0.0, 1.0, 1.0])
    assert ev.pck(1.0) == 1.0 and ev.pck(0.999) == 0.0


def test_keypoints_averaged_not_pooled():
    gt, vis, pred = _errors_along_z([[1.0, 1.0, 1.0], [3.0]])
    ev = EvalUtil(num_kp=2)
    ev.feed(gt, vis, pred)
    m = ev.get_measures(0.0, 4.0, 5)
    assert m.mean_epe == pytest.approx(2.0)  # pooled would be 1.5
    assert ev.pck(2.0) == pytest.approx(0.5)  # pooled would be 0.75
    np.testing.assert_allclose(m.pck_curve, [0.0, 0.5, 0.5, 1.0, 1.0])


def test_median_per_keypoint_then_mean():
    gt, vis, pred = _errors_along_z([[1.0, 2.0, 10.0], [4.0, 6.0]])
    ev = EvalUtil(num_kp=2)
    ev.feed(gt, vis, pred)
    assert ev.get_measures(0.0, 10.0, 11).median_epe == pytest.approx(3.5)


def test_invisible_points_ignored_and_empty_keypoints_skipped():
    gt, vis, _ = _errors_along_z([[1.0], [2.0]])
    ev = EvalUtil(num_kp=3)
    gt3 = np.concatenate([gt, np.full((1, 1, 3), 100.0)], axis=1)  # kp2: huge error, invisible
    ev.feed(gt3, np.concatenate([vis, [[False]]], axis=1), np.zeros_like(gt3))
    ev.feed(np.full((3, 3), 50.0), np.array([True, False, False]), np.full((3, 3), 50.0))  # kp0: zero error
    m = ev.get_measures(0.0, 4.0, 5)
    assert m.mean_epe == pytest.approx((0.5 + 2.0) / 2)  # kp2 skipped, not counted as 0
    with pytest.raises(ValueError):
        EvalUtil(2).get_measures(0.0, 1.0, 5)


def test_batched_and_single_feeds_agree():
    rng = np.random.default_rng(0)
    gt, pred = rng.normal(size=(6, 21, 3)), rng.normal(size=(6, 21, 3))
    vis = rng.random((6, 21)) > 0.3
    a, b = EvalUtil(), EvalUtil()
    a.feed(gt, vis, pred)
    for i in range(6):
        b.feed(gt[i], vis[i], pred[i])
    ma, mb = a.get_measures(0.0, 3.0, 30), b.get_measures(0.0, 3.0, 30)
    assert (ma.mean_epe, ma.median_epe, ma.auc) == (mb.mean_epe, mb.median_epe, mb.auc)


def test_procrustes_recovers_similarity_transform():
    rng = np.random.default_rng(1)
    gt = _random_hand(rng)
    rot = Rotation.random(4, random_state=2).as_matrix()
    pred = 1.7 * np.einsum("nij,nkj->nki", rot, gt) + rng.normal(size=(4, 1, 3)) * 100
    np.testing.assert_allclose(align_prediction(pred, gt, "procrustes"), gt, atol=1e-6)


def test_procrustes_matches_freihand_including_reflection():
    rng = np.random.default_rng(3)
    gt = _random_hand(rng)
    noisy = gt + rng.normal(scale=5.0, size=gt.shape)
    mirrored = gt * np.array([-1.0, 1.0, 1.0])  # best orthogonal map is a reflection
    for pred in (noisy, mirrored):
        ours = alignment.procrustes_align(pred, gt)
        for i in range(len(gt)):
            ref, R = _reference_align_w_scale(gt[i].copy(), pred[i].copy())
            np.testing.assert_allclose(ours[i], ref, atol=1e-9)
    _, R = _reference_align_w_scale(gt[0].copy(), mirrored[0].copy())
    assert np.linalg.det(R) == pytest.approx(-1.0)
    np.testing.assert_allclose(alignment.procrustes_align(mirrored, gt), gt, atol=1e-6)


def test_procrustes_with_vis_uses_visible_points_only():
    rng = np.random.default_rng(4)
    gt = _random_hand(rng, n=2)
    vis = np.ones((2, 21), bool)
    vis[:, [4, 8, 12]] = False
    pred = 0.5 * gt + 10.0
    pred[~vis] += 200.0  # corrupt the invisible points
    out = alignment.procrustes_align(pred, gt, vis)
    np.testing.assert_allclose(out[vis], gt[vis], atol=1e-6)
    ref, _ = _reference_align_w_scale(gt[0][vis[0]].copy(), pred[0][vis[0]].copy())
    np.testing.assert_allclose(out[0][vis[0]], ref, atol=1e-9)


def test_root_scale_inverts_normalisation():
    rng = np.random.default_rng(5)
    gt = _random_hand(rng)
    normed, _, scale = alignment.normalize_root_relative(gt, 0, (9, 10))
    assert np.allclose(normed[:, 0], 0.0) and np.allclose(
        np.linalg.norm(normed[:, 9] - normed[:, 10], axis=-1), 1.0
    )
    np.testing.assert_allclose(
        align_prediction(normed, gt, "root_scale", root=0, scale_bone=(9, 10)), gt, atol=1e-9
    )
    # not re-centred: an offset root prediction stays an error of offset * GT scale
    shifted = align_prediction(normed + [0.1, 0.0, 0.0], gt, "root_scale", root=0, scale_bone=(9, 10))
    np.testing.assert_allclose(
        shifted[..., 0] - gt[..., 0], np.broadcast_to(0.1 * scale[..., 0], (4, 21)), atol=1e-9
    )


def test_root_ratio_and_centroid_scale_undo_scale_and_shift():
    rng = np.random.default_rng(6)
    gt = _random_hand(rng)
    pred = 0.3 * gt - 42.0
    np.testing.assert_allclose(
        align_prediction(pred, gt, "root_ratio", root=9, scale_bone=(0, 9)), gt, atol=1e-9
    )
    np.testing.assert_allclose(align_prediction(pred, gt, "centroid_scale"), gt, atol=1e-9)


def test_centroid_scale_matches_minimal_hand_on_valid_points():
    rng = np.random.default_rng(7)
    gt, pred = _random_hand(rng, 3)[:, :5], _random_hand(rng, 3)[:, :5]
    vis = np.array([[1, 1, 0, 1, 1], [1, 1, 1, 1, 1], [0, 0, 0, 1, 0]], bool)
    out = alignment.centroid_scale_align(pred, gt, vis)
    for i in range(2):
        g, p = gt[i][vis[i]], pred[i][vis[i]]
        cg, cp = g.mean(0), p.mean(0)
        s = np.linalg.norm(g - cg, axis=1).mean() / np.linalg.norm(p - cp, axis=1).mean()
        np.testing.assert_allclose(out[i][vis[i]], cg + s * (p - cp), atol=1e-9)
    np.testing.assert_array_equal(out[2], pred[2])  # < 2 valid points: unchanged
    metrics = pose3d_metrics(pred, gt, vis, align="centroid_scale")
    assert metrics["num_samples"] == 2 and metrics["num_points"] == 9  # the 1-point frame is dropped


def test_pose3d_metrics_dict():
    rng = np.random.default_rng(8)
    gt = _random_hand(rng, 5)
    pred = gt + rng.normal(scale=15.0, size=gt.shape)
    m = pose3d_metrics(pred, gt)
    json.dumps(m)
    assert set(m) == {
        "mean_epe_mm",
        "median_epe_mm",
        "auc_20_50",
        "auc_0_50",
        "pck@20",
        "pck@50",
        "thresholds_mm",
        "pck_curve",
        "num_samples",
        "num_points",
        "protocol",
    }
    ev = EvalUtil()
    ev.feed(gt, None, pred)
    assert m["auc_20_50"] == pytest.approx(ev.get_measures(20.0, 50.0, 15).auc)
    assert m["auc_0_50"] == pytest.approx(ev.get_measures(0.0, 50.0, 20).auc)
    assert m["mean_epe_mm"] == pytest.approx(ev.get_measures(0.0, 50.0, 20).mean_epe)
    assert m["pck@20"] == pytest.approx(ev.pck(20.0))
    assert len(m["pck_curve"]) == len(m["thresholds_mm"]) == 20
    assert m["num_samples"] == 5 and m["num_points"] == 105
    with pytest.raises(ValueError):
        align_prediction(pred, gt, "bogus")
