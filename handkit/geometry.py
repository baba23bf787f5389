"""3D pose alignment helpers for evaluation and target preparation (numpy, batched).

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

from handkit.skeleton import HAND_PARENTS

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


# --------------------------------------------------------------------------- hand orientation
# Quaternions are (w, x, y, z), Hamilton product, acting on column vectors: v' = q v q^-1.

#: Below this rotation-vector half-angle sine the axis is undefined (treated as identity).
QUAT_AXIS_EPS = 1e-12


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (..., 3); cheaper than np.cross on small arrays."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        -1,
    )


def _norm(v: np.ndarray) -> np.ndarray:
    """Euclidean length over the last axis, keepdims."""
    return np.sqrt((v * v).sum(-1, keepdims=True))


def palm_frame(joints: np.ndarray, side: str) -> np.ndarray:
    """Palm rotation matrix (SPEC §6 "Orientation from 3D joints"), (..., 21, 3) -> (..., 3, 3).

    ``n = normalise((P5 - P0) x (P17 - P0))`` is the palm normal, ``d = normalise(P_M - P0)``
    with P_M the mean of P5, P9, P13, made orthogonal to n; the columns are ``[d, n x d, n]``.
    Left-hand convention: a left hand is a mirror image, so the cross product above points out
    of the *back* of a left hand; it is negated for ``side="left"`` so that n always points out
    of the palm (palmar), d towards the fingers, and the frame is right-handed for both sides.
    For mirrored joints ``M J`` (M a reflection) the left frame is ``M R diag(1, -1, 1)``:
    the same palmar and distal axes, and the third axis ulnar on a right hand, radial on a left.
    """
    if side not in ("left", "right"):
        raise ValueError(f"palm_frame: side must be 'left' or 'right', got {side!r}")
    j = np.asarray(joints, dtype=np.float64)
    if j.shape[-2:] != (21, 3):
        raise ValueError(f"palm_frame: joints must have shape (..., 21, 3), got {j.shape}")
    p0 = j[..., 0, :]
    n = _cross(j[..., 5, :] - p0, j[..., 17, :] - p0)
    if side == "left":
        n = -n
    n = n / _norm(n)
    d = (j[..., 5, :] + j[..., 9, :] + j[..., 13, :]) / 3.0 - p0
    d = d - (d * n).sum(-1, keepdims=True) * n
    d = d / _norm(d)
    return np.stack([d, _cross(n, d), n], axis=-1)


def rotmat_to_quat(rot: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) wxyz with w >= 0.

    Each quaternion is taken from the best-conditioned of the four trace-based formulas.
    """
    m = np.asarray(rot, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    a, b, c = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    e, f, g = m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] + m[..., 1, 2]
    # row k is 4 q_k * q (k = w, x, y, z); its diagonal entry is 4 q_k^2
    cand = np.stack(
        [1 + m00 + m11 + m22, a, b, c,
         a, 1 + m00 - m11 - m22, e, f,
         b, e, 1 - m00 + m11 - m22, g,
         c, f, g, 1 - m00 - m11 + m22],
        -1,
    ).reshape(*m.shape[:-2], 4, 4)  # fmt: skip
    sq = np.diagonal(cand, axis1=-2, axis2=-1)
    best = np.argmax(sq, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = q / _norm(q)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) wxyz (normalised here) -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.sqrt((q * q).sum(-1, keepdims=True))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        -1,
    ).reshape(*w.shape, 3, 3)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` (rotate by b, then by a), broadcasting (..., 4) wxyz."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def quat_inverse(q: np.ndarray) -> np.ndarray:
    """Inverse (..., 4) wxyz: the conjugate divided by the squared norm."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0]) / (q * q).sum(-1, keepdims=True)


def quat_continuous(q: np.ndarray) -> np.ndarray:
    """Sign-continuous sequence (N, 4) along axis 0: q_i is negated where q_i · q_{i-1} < 0."""
    q = np.asarray(q, dtype=np.float64)
    dots = (q[1:] * q[:-1]).sum(-1)
    signs = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return q * signs[:, None]


def quat_angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle (...,) in rad, in [0, pi], of unit quaternions (..., 4) wxyz."""
    q = np.asarray(q, dtype=np.float64)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def quat_power(q: np.ndarray, k: np.ndarray | float) -> np.ndarray:
    """``q^k`` on the axis-angle (SPEC §6 f3): same axis, k times the shortest-path angle.

    (..., 4) wxyz unit quaternions, k broadcastable to (...,); the identity for a zero rotation.
    """
    q = np.asarray(q, dtype=np.float64)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)  # shortest path: angle in [0, pi]
    k = np.asarray(k, dtype=np.float64)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    half = np.arctan2(s, q[..., 0])
    safe = s > QUAT_AXIS_EPS
    scale = np.where(safe, np.sin(k * half) / np.where(safe, s, 1.0), k)
    return np.concatenate([np.cos(k * half)[..., None], q[..., 1:] * scale[..., None]], -1)


def rotate_quat_frame(q: np.ndarray, frame_quat: np.ndarray) -> np.ndarray:
    """Express rotations (..., 4) wxyz given in frame A in frame B, where the unit quaternion
    ``frame_quat`` (4,) maps A to B: ``frame_quat ⊗ q ⊗ frame_quat^-1`` (the matrix ``F R(q) F^T``)."""
    return quat_multiply(quat_multiply(frame_quat, q), quat_inverse(frame_quat))


def _angle_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unsigned angle (...,) rad between vectors (..., 3), robust near 0 and pi."""
    return np.arctan2(_norm(_cross(u, v))[..., 0], (u * v).sum(-1))


def finger_bend_angles(joints: np.ndarray) -> np.ndarray:
    """Hand joints (..., 21, 3) -> (..., 6) rad, in ``INSPIRE_COMMANDS`` order (SPEC §6 f4):
    ``(rθ1, bθ1, bθ5, bθ9, bθ13, bθ17)``.

    ``bθj`` is the bending at joint j: the angle between the bone into j (parent -> j) and the
    bone out of it (j -> child), 0 for a straight chain. ``rθ1`` is the thumb rotation: the angle,
    seen along the palm's distal axis d (wrist -> mean of P5, P9, P13), between the thumb
    metacarpal (P1 -> P2) and the radial direction (P17 -> P5); 0 with the thumb in the palm plane
    beside the index, pi/2 with it pointing straight out of the palm. Both are unsigned, so the
    result is the same for a hand and its mirror image (no side needed).
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.shape[-2:] != (21, 3):
        raise ValueError(f"finger_bend_angles: joints must have shape (..., 21, 3), got {j.shape}")
    bases = np.array([1, 5, 9, 13, 17])
    parents = np.array([0, 0, 0, 0, 0])
    into = j[..., bases, :] - j[..., parents, :]
    out = j[..., bases + 1, :] - j[..., bases, :]
    bends = _angle_between(into, out)  # (..., 5)
    d = (j[..., 5, :] + j[..., 9, :] + j[..., 13, :]) / 3.0 - j[..., 0, :]
    d = d / _norm(d)

    def across_d(v):
        return v - (v * d).sum(-1, keepdims=True) * d

    rotation = _angle_between(across_d(j[..., 2, :] - j[..., 1, :]), across_d(j[..., 5, :] - j[..., 17, :]))
    return np.concatenate([rotation[..., None], bends], -1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def set_finger_bends(joints: np.ndarray, angles: np.ndarray, side: str) -> np.ndarray:
    """Re-pose a hand so that :func:`finger_bend_angles` returns ``angles``: the inverse of it.

    joints (..., 21, 3), angles (..., 6) rad in ``INSPIRE_COMMANDS`` order -> joints (..., 21, 3).
    The wrist and the index..little bases (hence the palm frame) stay; bone lengths are kept;
    every finger becomes straight beyond its base. A finger's first bone turns from its metacarpal
    direction towards the palm (``side`` gives the palmar normal) by its bend angle. The thumb
    metacarpal keeps its elevation from the palm's distal axis and is turned about that axis to
    the requested rotation; the thumb CMC (joint 1) then moves on its sphere about the wrist,
    towards where it was, until the CMC bend is the requested one.
    """
    j = np.array(joints, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    if a.shape[-1:] != (6,):
        raise ValueError(f"set_finger_bends: angles must have shape (..., 6), got {a.shape}")
    n = palm_frame(j, side)[..., :, 2]
    d = _unit(j[..., [5, 9, 13], :].mean(-2) - j[..., 0, :])
    lengths = np.linalg.norm(j[..., 1:, :] - j[..., list(HAND_PARENTS[1:]), :], axis=-1)  # bone into joint c: c - 1

    def straight(base: int, direction: np.ndarray) -> None:
        for k in range(1, 4):
            j[..., base + k, :] = j[..., base + k - 1, :] + lengths[..., base + k - 1, None] * direction

    for f, base in enumerate((5, 9, 13, 17)):
        u = _unit(j[..., base, :] - j[..., 0, :])
        w = _unit(n - (n * u).sum(-1, keepdims=True) * u)
        theta = a[..., 2 + f, None]
        straight(base, np.cos(theta) * u + np.sin(theta) * w)
    e1 = j[..., 5, :] - j[..., 17, :]
    e1 = _unit(e1 - (e1 * d).sum(-1, keepdims=True) * d)
    e2 = _unit(n - (n * e1).sum(-1, keepdims=True) * e1)
    rho, bend = a[..., 0, None], a[..., 1, None]
    phi = _angle_between(d, j[..., 2, :] - j[..., 1, :])[..., None]
    v = np.cos(phi) * d + np.sin(phi) * (np.cos(rho) * e1 + np.sin(rho) * e2)
    u1_old = _unit(j[..., 1, :] - j[..., 0, :])
    w1 = _unit(u1_old - (u1_old * v).sum(-1, keepdims=True) * v)
    j[..., 1, :] = j[..., 0, :] + lengths[..., 0, None] * (np.cos(bend) * v + np.sin(bend) * w1)
    straight(1, v)
    return j
