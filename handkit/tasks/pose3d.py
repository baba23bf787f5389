"""3D hand pose task: trains a 3DHandPoseNet variant and evaluates 3D PCK / AUC / EPE (SPEC §4)."""

from __future__ import annotations

from typing import Any

import lightning as L
import numpy as np
import torch
from torch import nn

from handkit.checks import check_loss_weights
from handkit.losses import pose3d_total_loss
from handkit.metrics.pose3d import align_prediction, pose3d_metrics
from handkit.skeleton import MIDDLE_MCP, REFERENCE_BONES, ROOT_JOINTS
from handkit.tasks.optim import adam_multistep, check_optimizer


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


class Pose3DTask(L.LightningModule):
    """LightningModule for 3D hand pose from one RGB crop.

    model: a network returning the dict of :class:`handkit.models.pose3dnet.Pose3DNet`.
    loss: keyword arguments of :func:`handkit.losses.pose3d_total_loss` (lambdas, use_bone_loss).
    optimizer: ``lr``, ``weight_decay``, ``milestones`` (epochs), ``gamma``.
    metric: the evaluation protocol, see :func:`score_pose3d` (``root_joint`` / ``scale_bone`` must
    match the DataModule's target normalisation).
    monitor: the metric checkpointing maximises.
    """

    def __init__(
        self,
        model: nn.Module,
        loss: dict[str, Any],
        optimizer: dict[str, Any],
        metric: dict[str, Any],
        monitor: str = "val/auc_20_50",
    ):
        super().__init__()
        self.save_hyperparameters(ignore=["model"])
        self.monitor = monitor
        self.curves: dict[str, dict[str, list[float]]] = {}
        self.model = model
        self.loss_args = dict(loss)
        self.optim_args = dict(optimizer)
        check_optimizer(self.optim_args)
        check_loss_weights("task.loss", self.loss_args)
        self.metric_args = dict(metric)
        # the training set's mean normalised pose, saved with the checkpoint (the "mean pose" reference)
        self.register_buffer("mean_pose", torch.full((21, 3), float("nan")))
        self._eval: dict[str, dict[str, list[np.ndarray]]] = {}

    def forward(self, images: torch.Tensor) -> dict[str, Any]:
        return self.model(images)

    def _loss(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
        out = self.model(batch["image"])
        terms = pose3d_total_loss(out, batch["heatmaps"], batch["joints3d"], joint_mask=batch["joint_valid"], **self.loss_args)
        return out, terms

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        _, terms = self._loss(batch)
        n = len(batch["image"])
        self.log_dict({f"train/{k}": v for k, v in terms.items() if k != "loss"}, batch_size=n)
        self.log("train/loss", terms["loss"], prog_bar=True, batch_size=n)
        return terms["loss"]

    # ----------------------------------------------------------------- evaluation
    def on_fit_start(self) -> None:
        dm = getattr(self.trainer, "datamodule", None)
        if dm is not None and hasattr(dm, "mean_pose"):
            self.mean_pose.copy_(torch.as_tensor(dm.mean_pose()))

    def _eval_step(self, stage: str, batch: dict[str, torch.Tensor]) -> None:
        out, terms = self._loss(batch)
        self.log(f"{stage}/loss", terms["loss"], batch_size=len(batch["image"]), prog_bar=stage == "val")
        preds = {stage: out["joints3d"].detach().float().cpu().numpy()}
        if torch.isfinite(self.mean_pose).all():
            preds[f"{stage}/mean_pose"] = np.broadcast_to(self.mean_pose.cpu().numpy(), preds[stage].shape)
        for key, pred in preds.items():
            acc = self._eval.setdefault(key, {"pred": [], "gt": [], "vis": []})
            acc["pred"].append(pred)
            acc["gt"].append(batch["kp3d_mm"].cpu().numpy())
            acc["vis"].append(batch["kp3d_valid"].cpu().numpy())

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step("val", batch)

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step("test", batch)

    def _finish(self, stage: str) -> None:
        for key in [k for k in self._eval if k == stage or k.startswith(stage + "/")]:
            acc = {name: np.concatenate(v) for name, v in self._eval.pop(key).items()}
            m = score_pose3d(acc["pred"], acc["gt"], acc["vis"], self.metric_args)
            self.log_dict({f"{key}/{k}": float(v) for k, v in m.items() if isinstance(v, float)}, prog_bar=False)
            self.curves[key] = {"thresholds_mm": m["thresholds_mm"], "pck_curve": m["pck_curve"]}

    def on_validation_epoch_end(self) -> None:
        self._finish("val")

    def on_test_epoch_end(self) -> None:
        self._finish("test")

    def configure_optimizers(self) -> dict[str, Any]:
        return adam_multistep(self.parameters(), self.optim_args)
