"""The pose task's 2D metrics: heatmaps decoded at their peaks, mapped back to image px, scored by
MMPose's PCK / AUC / EPE; the encoded targets of a split score (almost) perfectly."""

import numpy as np
import pytest

from handkit.codecs.heatmap import decode_heatmap_peaks, encode_heatmaps
from handkit.data.datamodule import Pose3DDataModule
from handkit.tasks.pose3d import score_pose2d


@pytest.mark.parametrize("canonical_side", [None, "right"])
def test_encoded_targets_score_perfectly_in_image_px(synth_crops, canonical_side):
    dm = Pose3DDataModule(str(synth_crops), batch_size=64, input_size=64, crop_enlarge=1.2, augment=None,
                          canonical_side=canonical_side)
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))
    maps = encode_heatmaps(batch["kp2d"], batch["kp2d_valid"], (16, 16), 4, sigma=1.0)
    uv, peak = decode_heatmap_peaks(maps, 4)
    m = score_pose2d(uv.numpy(), batch["crop_affine"].numpy(), batch["kp2d_image"].numpy(),
                     batch["kp2d_valid"].numpy(), batch["box_image"].numpy(), {})
    assert m["pck2d@0.2_bbox"] == 1.0 and m["num_points"] == int(batch["kp2d_valid"].sum())
    # a joint whose peak cell is on the map's border decodes within half a cell (2 crop px); the rest exactly
    scale = np.abs(batch["crop_affine"].numpy()[:, 0, 0]).mean()
    assert m["epe2d_px"] < 0.3 / scale
    assert peak[batch["kp2d_valid"]].min() > 0.6


def test_score_pose2d_is_in_image_px_and_uses_the_box():
    # crop = 0.5 x image, mirrored: a 2 crop px error is 4 image px; PCK@0.2 of a 10 px box counts < 2 px
    affine = np.array([[[-0.5, 0.0, 40.0], [0.0, 0.5, 0.0]]] * 2)
    gt = np.array([[[10.0, 10.0], [20.0, 30.0]], [[40.0, 50.0], [60.0, 10.0]]])
    crop = np.einsum("nij,nkj->nki", affine[..., :2], gt) + affine[:, None, :, 2]
    pred = crop + np.array([2.0, 0.0])
    vis = np.array([[True, True], [True, False]])
    boxes = np.array([[0.0, 0.0, 10.0, 5.0], [0.0, 0.0, 100.0, 100.0]])
    m = score_pose2d(pred, affine, gt, vis, boxes, {"pck2d_thr": 0.2})
    assert m["epe2d_px"] == pytest.approx(4.0) and m["num_points"] == 3
    assert m["pck2d_per_joint"] == [0.5, 0.0]  # 4 px: wrong for the 10 px box (2 px), right for the 100 px one (20 px)
    gt_nan = gt.copy()
    gt_nan[1, 1] = np.nan  # an unannotated joint is not scored even when marked visible
    assert score_pose2d(pred, affine, gt_nan, np.ones((2, 2), bool), boxes, {})["num_points"] == 3


def test_score_pose2d_scores_the_protocols_keypoints_only():
    affine = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    gt = np.array([[[10.0, 10.0], [20.0, 20.0], [30.0, 30.0]]])
    pred = gt + np.array([[[1.0, 0.0], [0.0, 0.0], [3.0, 4.0]]])
    boxes = np.array([[0.0, 0.0, 50.0, 50.0]])
    m = score_pose2d(pred, affine, gt, np.ones((1, 3), bool), boxes, {"keypoints": [0, 2]})
    assert m["num_points"] == 2 and m["epe2d_px"] == pytest.approx(3.0)
