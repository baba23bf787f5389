"""Root-relative normalisation and the evaluation alignments of 3D poses (numpy, batched).

All functions take poses of shape (..., K, 3) — any leading batch dims — and return arrays of
the same shape. Units are whatever the inputs use (mm in handkit, m in the reference scripts).
Each alignment maps the *prediction* onto the ground truth; the GT is never modified.

Protocols (DATASETS.md "Evaluation protocols"):

- :func:`root_scale_align` — RHD / STB (hand3d eval3d.py): normalised root-relative prediction
  times the GT reference-bone length, translated to the GT root.
- :func:`root_ratio_align` — Minimal-Hand re-implementation of RHD/STB: prediction re-centred on
  its own root, scaled by GT / predicted bone length, translated to the GT root.
- :func:`centroid_scale_align` — Dexter+Object / EgoDexter (Minimal-Hand ``global_align``):
  centroid of valid points + mean-distance scale ratio.
- :func:`procrustes_align` — FreiHAND ``align_w_scale``: similarity Procrustes after Frobenius
  normalisation; reflections allowed, as ``scipy.linalg.orthogonal_procrustes``.
"""

from __future__ import annotations

import numpy as np

#: Added to the Frobenius norms in FreiHAND's ``align_w_scale``.
PROCRUSTES_EPS = 1e-8
#: Floor for a predicted bone length / spread used as a divisor.
DIVISOR_FLOOR = 1e-12


def _valid_weights(vis: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """(..., K) bool or None -> (..., K, 1) float weights (all ones for None)."""
    if vis is None:
        return np.ones(shape[:-1] + (1,), dtype=np.float64)
    vis = np.broadcast_to(np.asarray(vis, dtype=bool), shape[:-1])
    return vis[..., None].astype(np.float64)


def normalize_root_relative(joints, root: int, scale_bone: tuple[int, int]):
    """Root-relative pose divided by the length of ``scale_bone`` (the training target).

    Works on numpy arrays and torch tensors alike. joints (..., K, 3) ->
    (normalised (..., K, 3), root position (..., 1, 3), scale (..., 1, 1)), so that
    ``joints == normalised * scale + root``.
    """
    i, j = scale_bone
    diff = joints[..., i, :] - joints[..., j, :]
    scale = ((diff * diff).sum(-1) ** 0.5)[..., None, None]
    root_xyz = joints[..., root : root + 1, :]
    return (joints - root_xyz) / scale, root_xyz, scale


def root_scale_align(pred: np.ndarray, gt: np.ndarray, root: int, scale_bone: tuple[int, int]) -> np.ndarray:
    """RHD protocol: ``pred * ||gt[i] - gt[j]|| + gt[root]``.

    ``pred`` is the network's normalised root-relative pose; as in hand3d's eval3d.py it is *not*
    re-centred (a non-zero predicted root joint stays an error). ``scale_bone = (i, j)``.
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    i, j = scale_bone
    scale = np.linalg.norm(gt[..., i, :] - gt[..., j, :], axis=-1)[..., None, None]
    return pred * scale + gt[..., root : root + 1, :]


def root_ratio_align(pred: np.ndarray, gt: np.ndarray, root: int, scale_bone: tuple[int, int]) -> np.ndarray:
    """Minimal-Hand RHD/STB protocol: ``gt[root] + s (pred - pred[root])``, s = GT / pred bone length."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    i, j = scale_bone
    gt_len = np.linalg.norm(gt[..., i, :] - gt[..., j, :], axis=-1)
    pred_len = np.linalg.norm(pred[..., i, :] - pred[..., j, :], axis=-1)
    scale = (gt_len / np.maximum(pred_len, DIVISOR_FLOOR))[..., None, None]
    return gt[..., root : root + 1, :] + scale * (pred - pred[..., root : root + 1, :])


def centroid_scale_align(pred: np.ndarray, gt: np.ndarray, vis: np.ndarray | None = None) -> np.ndarray:
    """DO / ED protocol: translate to the GT centroid and scale by the mean-distance ratio.

    Over the valid points of each sample (``vis`` (..., K), None = all):
    ``aligned = c_gt + s (pred - c_pred)``, ``s = mean ||gt - c_gt|| / mean ||pred - c_pred||``,
    applied to all K points. Samples with fewer than 2 valid points are returned unchanged
    (the protocol drops them; :func:`handkit.metrics.pose3d.pose3d_metrics` does).
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    w = _valid_weights(vis, pred.shape)
    n = w.sum(-2, keepdims=True)  # (..., 1, 1)
    ok = n >= 2
    n_safe = np.maximum(n, 1.0)
    c_gt = (gt * w).sum(-2, keepdims=True) / n_safe
    c_pred = (pred * w).sum(-2, keepdims=True) / n_safe
    spread_gt = (np.linalg.norm(gt - c_gt, axis=-1, keepdims=True) * w).sum(-2, keepdims=True) / n_safe
    spread_pred = (np.linalg.norm(pred - c_pred, axis=-1, keepdims=True) * w).sum(-2, keepdims=True) / n_safe
    scale = spread_gt / np.maximum(spread_pred, DIVISOR_FLOOR)
    return np.where(ok, c_gt + scale * (pred - c_pred), pred)


def procrustes_align(pred: np.ndarray, gt: np.ndarray, vis: np.ndarray | None = None) -> np.ndarray:
    """FreiHAND ``align_w_scale(gt, pred)``, batched.

    Both poses are centred on their mean and divided by their Frobenius norm (+1e-8);
    ``R, s = orthogonal_procrustes(gt_n, pred_n)`` (``R = U V^T`` from ``svd(gt_n^T pred_n)``,
    ``s`` = sum of singular values, det R = -1 allowed); ``aligned = (pred_n R^T) s ||gt_c|| + mean(gt)``.
    With ``vis`` (..., K) the transform is estimated from the valid points only and applied to all
    points; samples with no valid point are returned unchanged. ``vis=None`` is FreiHAND exactly.
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    w = _valid_weights(vis, pred.shape)
    n = w.sum(-2, keepdims=True)
    n_safe = np.maximum(n, 1.0)
    t_gt = (gt * w).sum(-2, keepdims=True) / n_safe
    t_pred = (pred * w).sum(-2, keepdims=True) / n_safe
    gt_c = (gt - t_gt) * w
    pred_c = pred - t_pred
    s_gt = np.sqrt((gt_c**2).sum(axis=(-2, -1), keepdims=True)) + PROCRUSTES_EPS
    s_pred = np.sqrt(((pred_c * w) ** 2).sum(axis=(-2, -1), keepdims=True)) + PROCRUSTES_EPS
    gt_n = gt_c / s_gt
    pred_n = pred_c / s_pred
    u, sing, vt = np.linalg.svd(np.swapaxes(gt_n, -1, -2) @ (pred_n * w))
    rot = u @ vt
    s = sing.sum(-1)[..., None, None]
    aligned = (pred_n @ np.swapaxes(rot, -1, -2)) * s * s_gt + t_gt
    return np.where(n > 0, aligned, pred)
