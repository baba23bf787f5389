"""3D hand pose task: trains a 3DHandPoseNet variant and evaluates 3D PCK / AUC / EPE (SPEC §4), and
the 2D joints of its last heatmaps (MMPose PCK@0.2 of the box, AUC, EPE in image px)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from handkit.checks import check_number
from handkit.codecs.heatmap import decode_heatmap_peaks, encode_heatmaps
from handkit.data.transforms import invert_affine
from handkit.losses import pose3d_total_loss
from handkit.metrics.pose2d import pose2d_metrics
from handkit.metrics.pose3d import score_pose3d
from handkit.tasks.base import HandTask
from handkit.tasks.gather import SampleStore

#: 2D metric settings of the task's ``metric`` block and their defaults (runs saved before they existed)
POSE2D_DEFAULTS = {"pck2d_thr": 0.2, "auc2d_norm_px": 30.0, "auc2d_thresholds": 20}


def score_pose2d(pred_crop: np.ndarray, crop_affine: np.ndarray, gt_image: np.ndarray, vis: np.ndarray,
                 boxes: np.ndarray, protocol: dict[str, Any]) -> dict:
    """Score 2D joints predicted in crop px (N, 21, 2) in image px: mapped back through the inverse of
    each sample's image -> crop ``crop_affine`` (N, 2, 3), against ``gt_image`` (N, 21, 2) image px
    (NaN where not annotated), visible (N, 21) and the hands' boxes (N, 4) xyxy image px, by
    :func:`handkit.metrics.pose2d.pose2d_metrics` (MMPose: PCK normalised by the box's longer side,
    AUC over a constant px normaliser, pooled EPE). protocol keys: :data:`POSE2D_DEFAULTS` and, as for
    the 3D metrics, ``keypoints`` (indices scored, null = all)."""
    settings = {k: protocol.get(k, v) for k, v in POSE2D_DEFAULTS.items()}
    kps = list(protocol.get("keypoints") or range(np.shape(gt_image)[1]))
    inv = invert_affine(crop_affine)  # (N, 2, 3)
    pred = np.einsum("nij,nkj->nki", inv[..., :2], np.asarray(pred_crop, np.float64)) + inv[:, None, :, 2]
    gt = np.asarray(gt_image, np.float64)
    vis = np.asarray(vis, bool) & np.isfinite(gt).all(-1)
    pred, gt, vis = pred[:, kps], gt[:, kps], vis[:, kps]
    return pose2d_metrics(pred, np.nan_to_num(gt), vis, np.asarray(boxes, np.float64),
                          pck_thr=settings["pck2d_thr"], auc_norm_px=settings["auc2d_norm_px"],
                          auc_thresholds=settings["auc2d_thresholds"])


class Pose3DTask(HandTask):
    """LightningModule for 3D hand pose from one RGB crop.

    model: a network returning the dict of :class:`handkit.models.pose3dnet.Pose3DNet` (its
    ``heatmap_stride`` gives the heatmap grid). codec: ``sigma``, the heatmap Gaussian in heatmap
    px. loss: keyword arguments of :func:`handkit.losses.pose3d_total_loss` (lambdas,
    use_bone_loss). optimizer: see :class:`HandTask`. metric: the evaluation protocol, see
    :func:`~handkit.metrics.pose3d.score_pose3d` (``root_joint`` / ``scale_bone`` must match the DataModule's target
    normalisation) and, for the 2D joints, :func:`score_pose2d`.

    Evaluation logs, per stage, the 3D metrics of :func:`score_pose3d` (and of the training mean
    pose under ``<stage>/mean_pose``), the 2D metrics of the last stack's heatmaps decoded at their
    peaks (:func:`handkit.codecs.heatmap.decode_heatmap_peaks`) in image px (``pck2d@0.2_bbox``,
    ``auc2d_0_30px``, ``epe2d_px``), and ``heatmap_peak``, the mean over visible joints of the
    last heatmaps' maximum (the targets peak at 1; a network that has not learnt them stays near 0).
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
        fields = {"pred": out["kp3d_norm"].float(), "gt": batch["kp3d"], "vis": batch["kp3d_valid"]}
        if all(k in batch for k in ("kp2d_image", "box_image", "crop_affine")):
            uv, peak = decode_heatmap_peaks(out["heatmaps"][-1], self.model.heatmap_stride)
            fields.update(pred2d=uv, peak2d=peak, gt2d=batch["kp2d_image"], vis2d=batch["kp2d_valid"],
                          box2d=batch["box_image"], affine2d=batch["crop_affine"])
        self._eval.setdefault(stage, SampleStore()).add(batch["index"], **fields)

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
        if "pred2d" in acc and len(acc["pred2d"]):
            vis2d = acc["vis2d"].astype(bool)
            m2 = score_pose2d(acc["pred2d"], acc["affine2d"], acc["gt2d"], vis2d, acc["box2d"], self.metric_args)
            logged.update({f"{stage}/{k}": float(v) for k, v in m2.items() if isinstance(v, float)})
            if vis2d.any():
                logged[f"{stage}/heatmap_peak"] = float(acc["peak2d"][vis2d].mean())
        self.log_evaluation(logged)
