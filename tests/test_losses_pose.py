"""3DHandPoseNet losses on hand-computed tiny cases."""

import math

import pytest
import torch
import torch.nn.functional as F

from handkit.losses import (
    bone_direction_loss,
    bone_length_loss,
    cascade_loss,
    feature_extraction_loss,
    heatmap_mse_loss,
    pose3d_total_loss,
    pose_regression_loss,
)
from handkit.skeleton import HAND_PARTS, PART_NAMES


def test_heatmap_mse_sums_joints_pixels_and_averages_batch():
    pred = torch.zeros(2, 1, 2, 2)
    target = torch.zeros(2, 1, 2, 2)
    target[0, 0, 0, 0] = 1.0  # sample 0: 1
    target[1, 0, 0, :] = 2.0  # sample 1: 4 + 4 = 8
    assert heatmap_mse_loss(pred, target).item() == pytest.approx(4.5)
    assert feature_extraction_loss([pred, pred], target).item() == pytest.approx(9.0)
    assert heatmap_mse_loss(pred, target, torch.tensor([[1.0], [0.0]])).item() == pytest.approx(0.5)
    with pytest.raises(ValueError):
        heatmap_mse_loss(pred, torch.zeros(2, 1, 4, 4))


def test_cascade_loss_area_pools_target_to_part_resolution():
    target = torch.arange(21 * 16, dtype=torch.float32).view(1, 21, 4, 4) / 100.0
    parts = {p: torch.zeros(1, len(HAND_PARTS[p]), 2, 2) for p in PART_NAMES}
    pooled = F.avg_pool2d(target, 2)  # (1, 21, 2, 2) block means
    expected = sum((pooled[:, list(HAND_PARTS[p])] ** 2).sum() for p in PART_NAMES)
    assert cascade_loss(parts, target).item() == pytest.approx(expected.item(), rel=1e-6)
    parts["thumb"] = pooled[:, list(HAND_PARTS["thumb"])]  # a perfect part adds nothing
    expected_wo_thumb = expected - (pooled[:, list(HAND_PARTS["thumb"])] ** 2).sum()
    assert cascade_loss(parts, target).item() == pytest.approx(expected_wo_thumb.item(), rel=1e-6)


def test_pose_regression_loss_per_part_normalisation():
    target = torch.zeros(1, 21, 3)
    joints = torch.zeros(1, 21, 3)
    joints[0, 0] = 1.0  # wrist error ||(1,1,1)||^2 = 3
    assert pose_regression_loss(joints, None, target).item() == pytest.approx(3 / 21)
    parts = {p: torch.zeros(1, len(HAND_PARTS[p]), 3) for p in PART_NAMES}
    parts["palm"][0, 0] = 1.0  # palm's first joint is the wrist
    parts["thumb"][0, 2, 0] = 2.0  # thumb tip error 4
    total = pose_regression_loss(joints, parts, target).item()
    assert total == pytest.approx(3 / 21 + 3 / 6 + 4 / 3)
    mask = torch.ones(1, 21)
    mask[0, 0] = 0.0
    assert pose_regression_loss(joints, parts, target, mask).item() == pytest.approx(4 / 3)


def _pose(seed=0):
    return torch.randn(2, 21, 3, generator=torch.Generator().manual_seed(seed))


def test_bone_losses_zero_for_identical_positive_otherwise():
    pose = _pose()
    assert bone_length_loss(pose, pose.clone()).item() == 0.0
    assert bone_direction_loss(pose, pose.clone()).item() == 0.0
    assert bone_length_loss(_pose(1), pose).item() > 0
    assert bone_direction_loss(_pose(1), pose).item() > 0


def test_bone_losses_hand_computed():
    pose = _pose()
    lengths = (
        pose[:, 1:] - pose[:, [0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19]]
    ).norm(dim=-1)
    # doubling the pose: every bone twice as long, same direction
    assert bone_length_loss(2 * pose, pose).item() == pytest.approx(lengths.sum(1).mean().item(), rel=1e-5)
    assert bone_direction_loss(2 * pose, pose).item() == pytest.approx(0.0, abs=1e-5)
    # joint 1 moved from +x to +y: bones (0,1) and (1,2) turn by 90 degrees, lengths unchanged
    target = torch.zeros(1, 21, 3)
    pred = torch.zeros(1, 21, 3)
    target[0, 1, 0] = 1.0
    pred[0, 1, 1] = 1.0
    assert bone_direction_loss(pred, target).item() == pytest.approx(2 * math.sqrt(2), rel=1e-6)
    assert bone_length_loss(pred, target).item() == pytest.approx(0.0, abs=1e-7)
    mask = torch.ones(1, 21)
    mask[0, 2] = 0.0  # drops bone (1, 2) and (2, 3)
    assert bone_direction_loss(pred, target, mask).item() == pytest.approx(math.sqrt(2), rel=1e-6)


def test_bone_loss_gradients_finite_with_zero_length_bones():
    target = _pose()
    for pred in (torch.zeros(2, 21, 3, requires_grad=True), target.clone().requires_grad_(True)):
        (bone_length_loss(pred, target) + bone_direction_loss(pred, target)).backward()
        assert torch.isfinite(pred.grad).all()


def test_total_loss_terms_and_weights():
    heat_target = torch.rand(2, 21, 8, 8)
    joints_target = _pose()
    base = {"heatmaps": [torch.rand(2, 21, 8, 8), torch.rand(2, 21, 8, 8)], "kp3d_norm": _pose(1)}
    out = pose3d_total_loss(base, heat_target, joints_target, use_bone_loss=False)
    assert set(out) == {"loss_fe", "loss_pr", "loss"}
    assert out["loss"].item() == pytest.approx(0.1 * out["loss_fe"].item() + out["loss_pr"].item(), rel=1e-6)

    cascade = dict(base)
    cascade["part_heatmaps"] = {p: torch.rand(2, len(HAND_PARTS[p]), 4, 4) for p in PART_NAMES}
    cascade["part_kp3d_norm"] = {p: torch.randn(2, len(HAND_PARTS[p]), 3) for p in PART_NAMES}
    out = pose3d_total_loss(
        cascade, heat_target, joints_target, use_bone_loss=True, joint_mask=torch.ones(2, 21)
    )
    assert set(out) == {"loss_fe", "loss_ca", "loss_pr", "loss_len", "loss_dir", "loss"}
    expected = (
        0.1 * (out["loss_fe"] + out["loss_ca"])
        + out["loss_pr"]
        + 0.001 * out["loss_len"]
        + 0.1 * out["loss_dir"]
    )
    assert out["loss"].item() == pytest.approx(expected.item(), rel=1e-6)
