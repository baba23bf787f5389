"""3D hand pose task: trains a 3DHandPoseNet variant and evaluates 3D PCK / AUC / EPE (SPEC §4)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from handkit.checks import check_number
from handkit.codecs.heatmap import encode_heatmaps
from handkit.losses import pose3d_total_loss
from handkit.metrics.pose3d import align_prediction, pose3d_metrics
from handkit.skeleton import MIDDLE_MCP, REFERENCE_BONES, ROOT_JOINTS
from handkit.tasks.base import HandTask
from handkit.tasks.gather import SampleStore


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


class Pose3DTask(HandTask):
    """LightningModule for 3D hand pose from one RGB crop.

    model: a network returning the dict of :class:`handkit.models.pose3dnet.Pose3DNet` (its
    ``heatmap_stride`` gives the heatmap grid). codec: ``sigma``, the heatmap Gaussian in heatmap
    px. loss: keyword arguments of :func:`handkit.losses.pose3d_total_loss` (lambdas,
    use_bone_loss). optimizer: see :class:`HandTask`. metric: the evaluation protocol, see
    :func:`score_pose3d` (``root_joint`` / ``scale_bone`` must match the DataModule's target
    normalisation).
    """

    def __init__(self, **task_config: Any):
        super().__init__(**task_config)
        check_number("task.codec.sigma", self.codec_args["sigma"], 0.0, 100.0, lo_open=True)
        self.curves: dict[str, dict[str, list[float]]] = {}
        # the training set's mean normalised pose, saved with the checkpoint (the "mean pose" reference)
        self.register_buffer("mean_pose", torch.full((21, 3), float("nan")))
        self._eval: dict[str, SampleStore] = {}

    def losses(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
        out = self.run_model(batch["image"])
        heatmaps = encode_heatmaps(batch["kp2d"], batch["kp2d_valid"], tuple(out["heatmaps"][0].shape[-2:]),
                                   self.model.heatmap_stride, self.codec_args["sigma"])
        terms = pose3d_total_loss(out, heatmaps, batch["kp3d_norm"], joint_mask=batch["kp3d_norm_valid"],
                                  **self.loss_args)
        return out, terms

    # ----------------------------------------------------------------- evaluation
    def on_fit_start(self) -> None:
        super().on_fit_start()
        dm = getattr(self.trainer, "datamodule", None)
        if dm is not None and hasattr(dm, "mean_pose"):
            self.mean_pose.copy_(torch.as_tensor(dm.mean_pose()))

    def evaluation_step(self, stage: str, batch: dict[str, torch.Tensor]) -> None:
        out, terms = self.losses(batch)
        self.log_evaluation_loss(stage, terms["loss"], len(batch["image"]))
        self._eval.setdefault(stage, SampleStore()).add(
            batch["index"], pred=out["kp3d_norm"].float(), gt=batch["kp3d"], vis=batch["kp3d_valid"])

    def finish_evaluation(self, stage: str) -> None:
        store = self._eval.pop(stage, None)
        if store is None:
            return
        acc = store.collect()  # the whole split, once, in dataset order (every rank)
        preds = {stage: acc["pred"]}
        if torch.isfinite(self.mean_pose).all():  # the "mean pose" reference: the training set's mean
            preds[f"{stage}/mean_pose"] = np.broadcast_to(self.mean_pose.cpu().numpy(), acc["pred"].shape)
        logged = {}
        for key, pred in preds.items():
            m = score_pose3d(pred, acc["gt"], acc["vis"], self.metric_args)
            logged.update({f"{key}/{k}": float(v) for k, v in m.items() if isinstance(v, float)})
            self.curves[key] = {"thresholds_mm": m["thresholds_mm"], "pck_curve": m["pck_curve"]}
        self.log_evaluation(logged)
