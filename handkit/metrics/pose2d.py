"""2D hand-pose metrics in image px: MMPose's PCK (bbox-normalised), AUC and EPE, and a metrics dict.

The definitions are MMPose 1.x's (``mmpose/evaluation/functional/keypoint_eval.py``:
``_calc_distances``, ``_distance_acc``, ``keypoint_pck_accuracy``, ``keypoint_auc``,
``keypoint_epe``; ``mmpose/evaluation/metrics/keypoint_2d_metrics.py``: ``PCKAccuracy`` with
``norm_item='bbox'``, ``AUC(norm_factor=30, num_thrs=20)``, ``EPE``), vectorised:

- distance of a point: ``|| (pred - gt) / (s, s) ||_2`` with the normaliser ``s`` applied to each
  axis before the norm (as ``_calc_distances``), stored as float32 (as MMPose's distance array);
- PCK of a joint: ``#(d < thr) / #scored`` over its scored instances (strict ``<``, compared in
  float32, as ``_distance_acc``); the PCK is the mean over the joints that have at least one scored
  instance (joints averaged with equal weight, never pooled; ``keypoint_pck_accuracy``);
- AUC: the mean of the joint-averaged PCK at thresholds ``i / T``, ``i = 0 .. T-1``, of distances
  divided by the constant ``norm_factor`` px (``keypoint_auc``). The grid starts at 0 and stops
  one step short of 1 (a left Riemann sum), so PCK(0) = 0 always and a perfect prediction scores
  ``(T - 1) / T`` (0.95 for T = 20), exactly as MMPose;
- EPE: the mean px distance pooled over all visible points (``keypoint_epe``; pooled, unlike
  :class:`handkit.metrics.pose3d.EvalUtil`, which averages keypoints).

Where this module departs from MMPose (on purpose, each documented where it applies): no scored
joint gives NaN (MMPose: 0, and -1 per joint); a non-finite prediction at a visible joint is an
infinite distance, i.e. wrong for PCK / AUC (the same as MMPose, whose NaN distance fails ``<``)
and an infinite EPE (MMPose: NaN); a non-finite ground truth or box where it is used and an
inverted box raise ``ValueError`` (MMPose silently scores NaN, or maps a negative normaliser to
1e6, which makes every joint correct). The EPE mean is accumulated in float64 (MMPose sums the
float32 distances in float32; the two agree to float32 rounding).
"""

from __future__ import annotations

import math
import numbers

import numpy as np

MMPOSE_REFERENCE = (
    "mmpose/evaluation/functional/keypoint_eval.py: keypoint_pck_accuracy, keypoint_auc, keypoint_epe; "
    "mmpose/evaluation/metrics/keypoint_2d_metrics.py: PCKAccuracy(norm_item='bbox'), AUC, EPE"
)
MAX_AUC_THRESHOLDS = 100_000


def _check_pose_inputs(pred, gt, visible) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """pred / gt (N, J, 2) in a common float dtype (at least float32, as fed), visible (N, J) bool."""
    pred = np.asarray(pred)
    gt = np.asarray(gt)
    for name, arr in (("pred", pred), ("gt", gt)):
        if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise ValueError(f"{name} must hold real numbers (px), got dtype {arr.dtype}")
    if pred.ndim != 3 or pred.shape[-1] != 2:
        raise ValueError(f"pred must be (N, J, 2) px, got shape {pred.shape}")
    if gt.shape != pred.shape:
        raise ValueError(f"gt must be (N, J, 2) px like pred {pred.shape}, got shape {gt.shape}")
    visible = np.asarray(visible)
    if visible.shape != pred.shape[:2]:
        raise ValueError(f"visible must be (N, J) = {pred.shape[:2]}, got shape {visible.shape}")
    if visible.dtype != bool:
        if not (np.issubdtype(visible.dtype, np.integer) or np.issubdtype(visible.dtype, np.floating)):
            raise ValueError(f"visible must be bool (or 0/1 numbers), got dtype {visible.dtype}")
        if np.isnan(visible.astype(np.float64)).any():
            raise ValueError("visible holds NaN; expected bool (or 0/1 numbers)")
        visible = visible > 0  # MMPose: mask > 0
    # Compute in the fed precision like MMPose (float32 keypoints stay float32), ints as float64.
    work = np.result_type(pred.dtype, gt.dtype, np.float32)
    pred, gt = pred.astype(work, copy=False), gt.astype(work, copy=False)
    bad = visible & ~np.isfinite(gt).all(-1)
    if bad.any():
        n, j = np.argwhere(bad)[0]
        raise ValueError(
            f"gt has non-finite coordinates at {int(bad.sum())} visible joint(s) "
            f"(first: instance {n}, joint {j})"
        )
    return pred, gt, visible


def _check_positive(name: str, value) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not math.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _check_num_thresholds(value) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Integral)
        or not 1 <= value <= MAX_AUC_THRESHOLDS
    ):
        raise ValueError(f"num_thresholds must be an integer in [1, {MAX_AUC_THRESHOLDS}], got {value!r}")
    return int(value)


def _bbox_normaliser(boxes, visible: np.ndarray) -> np.ndarray:
    """MMPose PCKAccuracy 'bbox' normaliser: ``max(x2 - x1, y2 - y1)`` per instance, (N,).

    Checked (finite, not inverted) only for instances with a visible joint; the others get 0.
    """
    n = visible.shape[0]
    boxes = np.asarray(boxes)
    if boxes.shape != (n, 4):
        raise ValueError(f"boxes must be (N, 4) = ({n}, 4) xyxy px, got shape {boxes.shape}")
    if not (np.issubdtype(boxes.dtype, np.integer) or np.issubdtype(boxes.dtype, np.floating)):
        raise ValueError(f"boxes must hold real numbers (xyxy px), got dtype {boxes.dtype}")
    boxes = boxes.astype(np.result_type(boxes.dtype, np.float32), copy=False)
    used = visible.any(1)
    bad = used & ~np.isfinite(boxes).all(1)
    if bad.any():
        raise ValueError(
            f"boxes: non-finite box for {int(bad.sum())} instance(s) with visible joints "
            f"(first: instance {int(np.argmax(bad))})"
        )
    with np.errstate(invalid="ignore"):
        size = boxes[:, 2:] - boxes[:, :2]
        inverted = used & (size < 0).any(1)
    if inverted.any():
        i = int(np.argmax(inverted))
        raise ValueError(
            f"boxes must be xyxy with x2 >= x1 and y2 >= y1; instance {i} is {boxes[i].tolist()}"
        )
    return np.where(used, size.max(1), 0).astype(size.dtype, copy=False)


def _normalised_distances(pred: np.ndarray, gt: np.ndarray, norm: np.ndarray) -> np.ndarray:
    """float32 (N, J): ``|| (pred - gt) / (s, s) ||`` per MMPose ``_calc_distances``; inf if not finite.

    ``norm`` (N,) must be > 0 wherever the result is used (others are divided by 1 instead).
    """
    norm = np.where(norm > 0, norm, np.ones((), norm.dtype))
    with np.errstate(invalid="ignore", over="ignore"):
        d = np.linalg.norm((pred - gt) / norm[:, None, None], axis=-1).astype(np.float32)
    d[~np.isfinite(d)] = np.inf
    return d


def _pck_at(dist: np.ndarray, scored: np.ndarray, thr: float) -> tuple[np.ndarray, float, int]:
    """Per-joint PCK (J,) (NaN where a joint has no scored instance), its joint mean, #joints scored.

    ``dist`` float32 with ``inf`` where not scored; correct iff ``d < float32(thr)`` (MMPose).
    """
    n_scored = scored.sum(0)
    n_correct = (dist < np.float32(thr)).sum(0)
    has = n_scored > 0
    per_joint = np.full(dist.shape[1], np.nan)
    per_joint[has] = n_correct[has] / n_scored[has]
    count = int(has.sum())
    return per_joint, (float(per_joint[has].mean()) if count else float("nan")), count


def pck_2d(pred, gt, visible, boxes, thr: float = 0.2) -> dict:
    """PCK@thr normalised by the ground-truth box, MMPose ``PCKAccuracy(norm_item='bbox')``.

    pred, gt (N, J, 2) px; visible (N, J) bool; boxes (N, 4) ground-truth boxes, xyxy px.
    Normaliser: ``s = max(x2 - x1, y2 - y1)`` of the instance's box (the longer box side, the
    current MMPose ``np.max(bboxes[2:] - bboxes[:2])``; early MMPose 1.x used ``np.max(bboxes[2:])``,
    i.e. ``max(x2, y2)`` of the xyxy box, a bug not reproduced here). A joint is correct when
    ``|| (pred - gt) / (s, s) || < thr`` (strict; the float32-stored distance against float32 thr,
    as MMPose, so a distance exactly at the threshold is wrong even where float64 rounding lands a
    hair below it). Instances whose box has ``s == 0`` are not scored (MMPose masks them);
    a non-finite prediction at a visible joint counts as wrong.

    Returns ``{"pck": float, "per_joint": (J,) float array, "num_joints": int, "num_points": int}``:
    the mean of the per-joint accuracies over the ``num_joints`` joints that have at least one
    scored instance (MMPose ``keypoint_pck_accuracy``'s ``avg_acc`` and ``cnt``); ``per_joint`` is
    NaN for a joint with no scored instance (MMPose: -1); ``pck`` is NaN when nothing is scored
    (MMPose: 0). ``num_points``: scored (instance, joint) pairs.
    """
    thr = _check_positive("thr", thr)
    pred, gt, visible = _check_pose_inputs(pred, gt, visible)
    norm = _bbox_normaliser(boxes, visible)
    scored = visible & (norm > 0)[:, None]
    dist = np.where(scored, _normalised_distances(pred, gt, norm), np.float32(np.inf))
    per_joint, pck, count = _pck_at(dist, scored, thr)
    return {"pck": pck, "per_joint": per_joint, "num_joints": count, "num_points": int(scored.sum())}


def auc_threshold_grid(num_thresholds: int = 20) -> np.ndarray:
    """MMPose ``keypoint_auc``'s grid of normalised thresholds: ``i / T`` for ``i = 0 .. T-1`` (float64)."""
    t = _check_num_thresholds(num_thresholds)
    return np.array([1.0 * i / t for i in range(t)])


def auc_2d(pred, gt, visible, norm_factor: float = 30.0, num_thresholds: int = 20) -> float:
    """AUC of the PCK curve with a constant px normaliser, MMPose ``keypoint_auc`` / ``AUC``.

    pred, gt (N, J, 2) px; visible (N, J) bool. Normaliser: the constant ``norm_factor`` px (MMPose
    default 30) for every instance. At each threshold ``t_i = i / T`` (``i = 0 .. T-1``,
    :func:`auc_threshold_grid`) the PCK is the joint-averaged accuracy of ``d / norm_factor < t_i``
    (as :func:`pck_2d`); AUC = ``sum_i (1/T) * PCK(t_i)``, accumulated in order like MMPose. So the
    thresholds cover 0 .. (T-1)/T * norm_factor px (0 .. 28.5 px by default), PCK(0) is 0 and a
    perfect prediction scores (T-1)/T. A non-finite prediction counts as wrong at every threshold.
    NaN when no joint is visible (MMPose: 0).
    """
    norm_factor = _check_positive("norm_factor", norm_factor)
    thresholds = auc_threshold_grid(num_thresholds)
    pred, gt, visible = _check_pose_inputs(pred, gt, visible)
    if not visible.any():
        return float("nan")
    # MMPose tiles [[norm_factor, norm_factor]] as float64; the division promotes to float64.
    norm = np.full(pred.shape[0], norm_factor, dtype=np.float64)
    dist = np.where(visible, _normalised_distances(pred, gt, norm), np.float32(np.inf))
    pcks = np.array([_pck_at(dist, visible, t)[1] for t in thresholds])
    return float(np.cumsum((1.0 / thresholds.size) * pcks)[-1])


def epe_2d(pred, gt, visible) -> float:
    """Mean end-point error in px, pooled over every visible point: MMPose ``keypoint_epe`` / ``EPE``.

    pred, gt (N, J, 2) px; visible (N, J) bool. No normaliser (MMPose divides by ones): the mean of
    ``||pred - gt||`` (float32-stored per point like MMPose, averaged in float64) over all visible
    (instance, joint) pairs, not per joint. ``inf`` if a visible prediction is not finite (MMPose:
    NaN); NaN when no joint is visible (MMPose: 0).
    """
    pred, gt, visible = _check_pose_inputs(pred, gt, visible)
    if not visible.any():
        return float("nan")
    dist = _normalised_distances(pred, gt, np.ones(pred.shape[0], dtype=np.float32))
    return float(dist[visible].astype(np.float64).mean())


def _key_number(x: float) -> str:
    return f"{x:g}"


def pose2d_metrics(
    pred,
    gt,
    visible,
    boxes,
    pck_thr: float = 0.2,
    auc_norm_px: float = 30.0,
    auc_thresholds: int = 20,
) -> dict:
    """All 2D pose numbers of one evaluation (MMPose definitions), JSON-serialisable.

    pred, gt (N, J, 2) px; visible (N, J) bool; boxes (N, 4) ground-truth boxes, xyxy px.
    Keys: ``pck2d@{pck_thr}_bbox`` (:func:`pck_2d`, box normaliser max(w, h), strict ``<``);
    ``pck2d_per_joint`` (list, ``None`` for a joint with no scored instance);
    ``auc2d_0_{auc_norm_px}px`` (:func:`auc_2d`, constant normaliser ``auc_norm_px`` px,
    ``auc_thresholds`` thresholds i/T, i < T); ``epe2d_px`` (:func:`epe_2d`, pooled px);
    ``num_samples`` (instances with a visible joint), ``num_points`` (visible points, scored by
    AUC / EPE), ``num_pck_points`` (points scored by PCK: zero-size boxes drop out),
    ``num_pck_joints`` (joints averaged by PCK), ``num_nonfinite_pred`` (visible points whose
    prediction is not finite, counted wrong / infinite); ``protocol`` (the settings and
    normalisers). Values are NaN when nothing is visible.
    """
    pck_thr = _check_positive("pck_thr", pck_thr)
    auc_norm_px = _check_positive("auc_norm_px", auc_norm_px)
    auc_thresholds = _check_num_thresholds(auc_thresholds)
    pck = pck_2d(pred, gt, visible, boxes, thr=pck_thr)
    pred_a, _, vis = _check_pose_inputs(pred, gt, visible)
    return {
        f"pck2d@{_key_number(pck_thr)}_bbox": pck["pck"],
        f"auc2d_0_{_key_number(auc_norm_px)}px": auc_2d(pred, gt, visible, auc_norm_px, auc_thresholds),
        "epe2d_px": epe_2d(pred, gt, visible),
        "pck2d_per_joint": [None if math.isnan(v) else float(v) for v in pck["per_joint"]],
        "num_samples": int(vis.any(1).sum()),
        "num_points": int(vis.sum()),
        "num_pck_points": pck["num_points"],
        "num_pck_joints": pck["num_joints"],
        "num_nonfinite_pred": int((vis & ~np.isfinite(pred_a).all(-1)).sum()),
        "protocol": {
            "reference": MMPOSE_REFERENCE,
            "units": "px",
            "distance": "l2 of per-axis normalised offset, stored float32",
            "nonfinite_pred": "infinite distance (wrong for pck / auc, inf epe)",
            "pck": {
                "thr": pck_thr,
                "normaliser": "bbox_max_side",  # max(x2 - x1, y2 - y1) of the ground-truth box
                "box_format": "xyxy_px",
                "correct_if": "distance / normaliser < thr",
                "average": "mean over joints with a scored instance",
                "zero_size_box": "instance not scored",
            },
            "auc": {
                "normaliser": "constant_px",
                "norm_factor_px": auc_norm_px,
                "num_thresholds": auc_thresholds,
                "thresholds": "i / num_thresholds for i in 0 .. num_thresholds - 1",
                "correct_if": "distance / norm_factor_px < threshold",
                "integration": "mean of the joint-averaged pck over the thresholds",
            },
            "epe": {"normaliser": "none", "average": "pooled over visible points"},
        },
    }
