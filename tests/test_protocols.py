"""Evaluation protocols of the pose task (handkit.metrics.pose3d.score_pose3d) on constructed cases."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from handkit.config import CONF_DIR
from handkit.metrics.pose3d import score_pose3d

PROTOCOLS = {p.stem: yaml.safe_load(p.read_text()) for p in (Path(CONF_DIR) / "protocol").glob("*.yaml")}
TRAINED = {"root_joint": "middle_mcp", "scale_bone": "middle_mcp_pip"}


def _protocol(name):
    return {**TRAINED, **PROTOCOLS[name]}


def _hands(n=4, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([-60, -60, 400], [60, 60, 500], (n, 21, 3))


def test_do_ed_scores_only_valid_fingertips_after_centroid_scale():
    gt = _hands()
    gt[:, [j for j in range(21) if j not in (4, 8, 12, 16, 20)]] = np.nan  # fingertip-only annotation
    vis = np.isfinite(gt).all(-1)
    vis[3, [4, 8, 12, 16]] = False  # frame 3 keeps a single tip: dropped (needs >= 2)
    pred = 0.01 * (np.nan_to_num(gt) - 20.0)  # any scale and offset: the protocol aligns them away
    m = score_pose3d(pred, gt, vis, _protocol("do_ed"))
    assert m["num_samples"] == 3 and m["num_points"] == 15
    assert m["mean_epe_mm"] < 1e-6 and m["auc_20_50"] == pytest.approx(1.0)


def test_rhd_palm_root_and_root_scale_recover_an_exact_prediction():
    gt = _hands()
    root, bone = gt[:, 9:10], np.linalg.norm(gt[:, 10] - gt[:, 9], axis=-1)[:, None, None]
    pred = (gt - root) / bone  # the network's normalised target, predicted exactly
    m = score_pose3d(pred, gt, np.ones(gt.shape[:2], bool), _protocol("rhd"))
    assert m["mean_epe_mm"] < 1e-6 and m["pck@20"] == 1.0 and m["auc_20_50"] == 1.0
    # a prediction wrong only at the wrist: the palm midpoint halves its error
    off = pred.copy()
    off[:, 0, 0] += 10.0 / bone[:, 0, 0]
    wrist_only = score_pose3d(off, gt, np.ones(gt.shape[:2], bool), {**_protocol("rhd"), "palm_root": False})
    palm = score_pose3d(off, gt, np.ones(gt.shape[:2], bool), _protocol("rhd"))
    assert palm["mean_epe_mm"] == pytest.approx(wrist_only["mean_epe_mm"] / 2)


def test_freihand_procrustes_removes_rotation_and_scale():
    gt = _hands()
    c = np.cos(0.4)
    R = np.array([[c, -np.sin(0.4), 0], [np.sin(0.4), c, 0], [0, 0, 1]])
    pred = 0.5 * gt @ R.T + 7.0
    m = score_pose3d(pred, gt, np.ones(gt.shape[:2], bool), _protocol("freihand"))
    assert m["mean_epe_mm"] < 1e-6 and len(m["pck_curve"]) == 100
