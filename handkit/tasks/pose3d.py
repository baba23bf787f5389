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
        self._eval: dict[str, dict[str, list[np.ndarray]]] = {}

    def losses(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
        out = self.run_model(batch["image"])
        heatmaps = encode_heatmaps(batch["kp2d"], batch["kp2d_valid"], tuple(out["heatmaps"][0].shape[-2:]),
                                   self.model.heatmap_stride, self.codec_args["sigma"])
        terms = pose3d_total_loss(out, heatmaps, batch["kp3d_norm"], joint_mask=batch["kp3d_norm_valid"],
                                  **self.loss_args)
        return out, terms

    # ----------------------------------------------------------------- evaluation
    def on_fit_start(self) -> None:
        dm = getattr(self.trainer, "datamodule", None)
        if dm is not None and hasattr(dm, "mean_pose"):
            self.mean_pose.copy_(torch.as_tensor(dm.mean_pose()))

    def evaluation_step(self, stage: str, batch: dict[str, torch.Tensor]) -> None:
        out, terms = self.losses(batch)
        self.log(f"{stage}/loss", terms["loss"], batch_size=len(batch["image"]), prog_bar=stage == "val")
        preds = {stage: out["kp3d_norm"].detach().float().cpu().numpy()}
        if torch.isfinite(self.mean_pose).all():
            preds[f"{stage}/mean_pose"] = np.broadcast_to(self.mean_pose.cpu().numpy(), preds[stage].shape)
        for key, pred in preds.items():
            acc = self._eval.setdefault(key, {"pred": [], "gt": [], "vis": []})
            acc["pred"].append(pred)
            acc["gt"].append(batch["kp3d"].cpu().numpy())
            acc["vis"].append(batch["kp3d_valid"].cpu().numpy())

    def finish_evaluation(self, stage: str) -> None:
        for key in [k for k in self._eval if k == stage or k.startswith(stage + "/")]:
            acc = {name: np.concatenate(v) for name, v in self._eval.pop(key).items()}
            m = score_pose3d(acc["pred"], acc["gt"], acc["vis"], self.metric_args)
            self.log_dict({f"{key}/{k}": float(v) for k, v in m.items() if isinstance(v, float)}, prog_bar=False)
            self.curves[key] = {"thresholds_mm": m["thresholds_mm"], "pck_curve": m["pck_curve"]}
