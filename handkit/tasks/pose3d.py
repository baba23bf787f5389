"""3D hand pose task: trains a 3DHandPoseNet variant and evaluates 3D PCK / AUC / EPE (SPEC §4)."""

from __future__ import annotations

from typing import Any

import lightning as L
import numpy as np
import torch
from torch import nn

from handkit.losses import pose3d_total_loss
from handkit.metrics.pose3d import align_prediction, pose3d_metrics
from handkit.skeleton import REFERENCE_BONES, ROOT_JOINTS


class Pose3DTask(L.LightningModule):
    """LightningModule for 3D hand pose from one RGB crop.

    model: a network returning the dict of :class:`handkit.models.pose3dnet.Pose3DNet`.
    loss: keyword arguments of :func:`handkit.losses.pose3d_total_loss` (lambdas, use_bone_loss).
    optimizer: ``lr``, ``weight_decay``, ``milestones`` (epochs), ``gamma``.
    metric: ``alignment`` (see :func:`handkit.metrics.pose3d.align_prediction`), ``root_joint``,
    ``scale_bone`` (must match the DataModule's target normalisation). The prediction is brought to
    mm by that alignment, then :func:`handkit.metrics.pose3d.pose3d_metrics` (EvalUtil) scores it.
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
        self.metric_args = dict(metric)
        self.mean_pose: np.ndarray | None = None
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
        self._set_mean_pose()

    def on_test_start(self) -> None:
        self._set_mean_pose()

    def on_validation_start(self) -> None:
        self._set_mean_pose()

    def _set_mean_pose(self) -> None:
        dm = getattr(self.trainer, "datamodule", None)
        if self.mean_pose is None and dm is not None and hasattr(dm, "mean_pose"):
            self.mean_pose = dm.mean_pose()

    def _to_mm(self, pred_norm: np.ndarray, gt_mm: np.ndarray) -> np.ndarray:
        """Normalised root-relative prediction -> mm by the configured alignment with the GT."""
        return align_prediction(
            pred_norm,
            gt_mm,
            mode=self.metric_args["alignment"],
            root=ROOT_JOINTS[self.metric_args["root_joint"]],
            scale_bone=REFERENCE_BONES[self.metric_args["scale_bone"]],
        )

    def _eval_step(self, stage: str, batch: dict[str, torch.Tensor]) -> None:
        out, terms = self._loss(batch)
        self.log(f"{stage}/loss", terms["loss"], batch_size=len(batch["image"]), prog_bar=stage == "val")
        gt = batch["kp3d_mm"].cpu().numpy()
        vis = batch["joint_valid"].cpu().numpy()
        preds = {stage: out["joints3d"].detach().float().cpu().numpy()}
        if self.mean_pose is not None:
            preds[f"{stage}/mean_pose"] = np.broadcast_to(self.mean_pose, gt.shape)
        for key, pred in preds.items():
            acc = self._eval.setdefault(key, {"pred": [], "gt": [], "vis": []})
            acc["pred"].append(self._to_mm(pred, gt))
            acc["gt"].append(gt)
            acc["vis"].append(vis)

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step("val", batch)

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step("test", batch)

    def _finish(self, stage: str) -> None:
        for key in [k for k in self._eval if k == stage or k.startswith(stage + "/")]:
            acc = {name: np.concatenate(v) for name, v in self._eval.pop(key).items()}
            m = pose3d_metrics(acc["pred"], acc["gt"], acc["vis"], align="none")
            self.log_dict({f"{key}/{k}": float(v) for k, v in m.items() if isinstance(v, float)}, prog_bar=False)
            self.curves[key] = {"thresholds_mm": m["thresholds_mm"], "pck_curve": m["pck_curve"]}

    def on_validation_epoch_end(self) -> None:
        self._finish("val")

    def on_test_epoch_end(self) -> None:
        self._finish("test")

    def configure_optimizers(self) -> dict[str, Any]:
        opt = torch.optim.Adam(self.parameters(), lr=self.optim_args["lr"], weight_decay=self.optim_args.get("weight_decay", 0.0))
        sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=list(self.optim_args["milestones"]), gamma=self.optim_args["gamma"])
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": self.optim_args.get("interval", "epoch")}}
