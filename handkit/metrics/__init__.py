"""Evaluation metrics; one module per task (pose3d: 3D hand pose)."""

from handkit.metrics.pose3d import ALIGN_MODES, EvalUtil, PoseMeasures, align_prediction, pose3d_metrics

__all__ = ["ALIGN_MODES", "EvalUtil", "PoseMeasures", "align_prediction", "pose3d_metrics"]
