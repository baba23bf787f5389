"""3D hand-pose metrics: the reference EvalUtil (hand3d / FreiHAND), alignments, a metrics dict.

:class:`EvalUtil` reproduces lmb-freiburg's ``EvalUtil`` exactly (DATASETS.md, Evaluation
protocols A): per-keypoint distance lists (only where visible), ``pck_k(t) = mean(d_k <= t)``
(inclusive), ``auc_k = trapezoid(pck_k, t) / trapezoid(1, t)``, and keypoints averaged with equal
weight (never pooled); keypoints without samples are skipped. Distances are computed in float64.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from handkit import alignment
from handkit.skeleton import MIDDLE_MCP, NUM_HAND_JOINTS, REFERENCE_BONES, ROOT_JOINTS, WRIST

ALIGN_MODES = ("none", "root_scale", "root_ratio", "procrustes", "centroid_scale")


@dataclasses.dataclass(frozen=True)
class PoseMeasures:
    """Output of :meth:`EvalUtil.get_measures`, in the units of the fed poses.

    mean_epe: mean over keypoints of the per-keypoint mean error.
    median_epe: mean over keypoints of the per-keypoint median error.
    auc: mean over keypoints of the normalised area under the per-keypoint PCK curve.
    thresholds: (T,) thresholds; pck_curve: (T,) PCK averaged over keypoints.
    """

    mean_epe: float
    median_epe: float
    auc: float
    thresholds: np.ndarray
    pck_curve: np.ndarray


class EvalUtil:
    """Accumulates per-keypoint Euclidean errors over batches; then :meth:`get_measures`."""

    def __init__(self, num_kp: int = NUM_HAND_JOINTS):
        self.num_kp = num_kp
        self._dist: list[np.ndarray] = []  # (N, K) float64 chunks
        self._vis: list[np.ndarray] = []  # (N, K) bool chunks

    def feed(self, gt: np.ndarray, vis: np.ndarray | None, pred: np.ndarray) -> None:
        """gt, pred (N, K, D) or (K, D); vis (N, K) / (K,) bool, None = all visible."""
        gt = np.asarray(gt, dtype=np.float64)
        pred = np.asarray(pred, dtype=np.float64)
        if gt.shape != pred.shape or gt.shape[-2] != self.num_kp:
            raise ValueError(f"gt {gt.shape} / pred {pred.shape} do not match num_kp={self.num_kp}")
        dist = np.linalg.norm(gt - pred, axis=-1).reshape(-1, self.num_kp)
        vis = np.ones(dist.shape, bool) if vis is None else np.asarray(vis, dtype=bool).reshape(dist.shape)
        self._dist.append(dist)
        self._vis.append(vis)

    def _per_keypoint(self) -> list[np.ndarray]:
        """Sorted visible distances of each keypoint that has at least one sample."""
        if not self._dist:
            return []
        dist = np.concatenate(self._dist)
        vis = np.concatenate(self._vis)
        return [np.sort(dist[vis[:, k], k]) for k in range(self.num_kp) if vis[:, k].any()]

    def pck(self, threshold: float) -> float:
        """PCK at one threshold (inclusive), averaged over keypoints with samples."""
        per_kp = self._per_keypoint()
        if not per_kp:
            raise ValueError("EvalUtil: no visible keypoint was fed")
        return float(np.mean([np.searchsorted(d, threshold, side="right") / d.size for d in per_kp]))

    def get_measures(self, vmin: float, vmax: float, steps: int) -> PoseMeasures:
        """Mean / median EPE, AUC and the PCK curve on ``linspace(vmin, vmax, steps)``."""
        if steps < 2 or vmax <= vmin:
            raise ValueError("need steps >= 2 and vmax > vmin")
        per_kp = self._per_keypoint()
        if not per_kp:
            raise ValueError("EvalUtil: no visible keypoint was fed")
        thresholds = np.linspace(vmin, vmax, steps)
        norm = np.trapezoid(np.ones_like(thresholds), thresholds)
        curves = np.stack([np.searchsorted(d, thresholds, side="right") / d.size for d in per_kp])
        aucs = np.trapezoid(curves, thresholds, axis=1) / norm
        return PoseMeasures(
            mean_epe=float(np.mean([d.mean() for d in per_kp])),
            median_epe=float(np.mean([np.median(d) for d in per_kp])),
            auc=float(aucs.mean()),
            thresholds=thresholds,
            pck_curve=curves.mean(0),
        )


def align_prediction(
    pred: np.ndarray,
    gt: np.ndarray,
    mode: str,
    root: int = WRIST,
    scale_bone: tuple[int, int] = REFERENCE_BONES["middle_mcp_pip"],
    vis: np.ndarray | None = None,
) -> np.ndarray:
    """Align pred (N, K, 3) onto gt (N, K, 3) by one protocol (see :mod:`handkit.alignment`).

    none: unchanged. root_scale: RHD (pred normalised root-relative, times GT ``scale_bone``
    length, plus GT root). root_ratio: Minimal-Hand RHD variant. procrustes: FreiHAND
    ``align_w_scale``. centroid_scale: DO/ED. ``root``/``scale_bone`` are used by the root modes,
    ``vis`` (N, K) by procrustes / centroid_scale (points used to estimate the transform).
    """
    if mode == "none":
        return np.asarray(pred, dtype=np.float64)
    if mode == "root_scale":
        return alignment.root_scale_align(pred, gt, root, scale_bone)
    if mode == "root_ratio":
        return alignment.root_ratio_align(pred, gt, root, scale_bone)
    if mode == "procrustes":
        return alignment.procrustes_align(pred, gt, vis)
    if mode == "centroid_scale":
        return alignment.centroid_scale_align(pred, gt, vis)
    raise ValueError(f"unknown alignment {mode!r}; expected one of {ALIGN_MODES}")


def _range_key(lo: float, hi: float) -> str:
    return f"{lo:g}_{hi:g}"


def pose3d_metrics(
    pred: np.ndarray,
    gt_mm: np.ndarray,
    vis: np.ndarray | None = None,
    align: str = "none",
    root: int = WRIST,
    scale_bone: tuple[int, int] = REFERENCE_BONES["middle_mcp_pip"],
    curve_mm: tuple[float, float, int] = (0.0, 50.0, 20),
    auc_mm: Sequence[tuple[float, float, int]] = ((20.0, 50.0, 15), (0.0, 50.0, 20)),
    pck_mm: Sequence[float] = (20.0, 50.0),
    min_valid_points: int = 1,
) -> dict:
    """All 3D pose numbers of one evaluation, JSON-serialisable (floats / lists / str / int).

    pred (N, K, 3): mm, or normalised root-relative for ``align="root_scale"``; gt_mm (N, K, 3)
    in mm; vis (N, K) bool (None = all). The prediction is aligned (:func:`align_prediction`),
    then EvalUtil is fed the visible points. Samples with fewer than ``min_valid_points`` visible
    points are dropped (2 for the DO/ED protocol; ``centroid_scale`` forces at least 2).

    Keys: ``mean_epe_mm``, ``median_epe_mm`` and ``pck_curve`` / ``thresholds_mm`` on the
    ``curve_mm`` grid (vmin, vmax, steps); ``auc_{lo}_{hi}`` for each (lo, hi, steps) of ``auc_mm``
    (defaults: ``auc_20_50`` on 20..50 mm / 15 steps as Minimal-Hand, ``auc_0_50`` on 0..50 mm /
    20 steps as hand3d's eval3d.py); ``pck@{t}`` for each ``pck_mm`` (inclusive, keypoint-
    averaged); ``num_samples``, ``num_points`` (visible points fed); ``protocol`` (the settings).
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt_mm = np.asarray(gt_mm, dtype=np.float64)
    num_kp = gt_mm.shape[-2]
    vis = np.ones(gt_mm.shape[:-1], bool) if vis is None else np.asarray(vis, dtype=bool)
    if align == "centroid_scale":
        min_valid_points = max(min_valid_points, 2)
    vis = vis & (vis.sum(-1, keepdims=True) >= min_valid_points)
    aligned = align_prediction(pred, gt_mm, align, root=root, scale_bone=tuple(scale_bone), vis=vis)

    ev = EvalUtil(num_kp)
    ev.feed(gt_mm, vis, aligned)
    curve = ev.get_measures(*curve_mm)
    out = {
        "mean_epe_mm": curve.mean_epe,
        "median_epe_mm": curve.median_epe,
    }
    for lo, hi, steps in auc_mm:
        out[f"auc_{_range_key(lo, hi)}"] = ev.get_measures(lo, hi, steps).auc
    for t in pck_mm:
        out[f"pck@{t:g}"] = ev.pck(t)
    out.update(
        thresholds_mm=curve.thresholds.tolist(),
        pck_curve=curve.pck_curve.tolist(),
        num_samples=int(vis.any(-1).sum()),
        num_points=int(vis.sum()),
        protocol={
            "align": align,
            "root": int(root),
            "scale_bone": [int(b) for b in scale_bone],
            "curve_mm": [float(curve_mm[0]), float(curve_mm[1]), int(curve_mm[2])],
            "auc_mm": [[float(lo), float(hi), int(s)] for lo, hi, s in auc_mm],
            "min_valid_points": int(min_valid_points),
        },
    )
    return out


def score_pose3d(pred_norm: np.ndarray, gt_mm: np.ndarray, vis: np.ndarray, protocol: dict[str, Any]) -> dict:
    """Score normalised predictions (N, 21, 3) against GT mm by an evaluation protocol.

    protocol keys: ``alignment`` (:func:`handkit.metrics.pose3d.align_prediction`), ``root_joint``,
    ``scale_bone`` (the training normalisation), ``palm_root`` (RHD reference: joint 0 of GT and
    prediction replaced by the wrist / middle-MCP midpoint after alignment), ``keypoints`` (indices
    scored, null = all 21), ``curve_mm`` and ``auc_mm`` (EvalUtil grids), ``min_valid_points``.
    """
    vis = vis & np.isfinite(gt_mm).all(-1)
    gt = np.nan_to_num(gt_mm)
    aligned = align_prediction(
        pred_norm, gt, mode=protocol["alignment"], root=ROOT_JOINTS[protocol["root_joint"]],
        scale_bone=REFERENCE_BONES[protocol["scale_bone"]], vis=vis,
    )
    if protocol.get("palm_root"):
        both = vis[:, 0] & vis[:, MIDDLE_MCP]
        for a in (aligned, gt):
            a[:, 0] = np.where(both[:, None], 0.5 * (a[:, 0] + a[:, MIDDLE_MCP]), a[:, 0])
        vis = vis.copy()
        vis[:, 0] &= both
    kps = list(protocol.get("keypoints") or range(gt.shape[1]))
    grids = {k: protocol[k] for k in ("curve_mm", "auc_mm", "min_valid_points") if protocol.get(k) is not None}
    return pose3d_metrics(aligned[:, kps], gt[:, kps], vis[:, kps], align="none", **grids)
