"""3DHandPoseNet: registry, output shapes, both ablation variants learn a fixed batch."""

import pytest
import torch

from handkit.losses import pose3d_total_loss
from handkit.models import create_model, list_models
from handkit.models.pose3dnet import Pose3DNet
from handkit.skeleton import HAND_PARTS, PART_NAMES

TINY = {
    "input_size": 32,
    "channels": 16,
    "hourglass_depth": 2,
    "part_channels": 8,
    "fc_hidden": 64,
    "fc_grid": 4,
}


def _check_outputs(out, batch, heat, cascade):
    assert len(out["heatmaps"]) == 2
    assert all(h.shape == (batch, 21, heat, heat) for h in out["heatmaps"])
    assert out["kp3d_norm"].shape == (batch, 21, 3)
    assert ("part_heatmaps" in out) == ("part_kp3d_norm" in out) == cascade
    if cascade:
        assert tuple(out["part_heatmaps"]) == tuple(out["part_kp3d_norm"]) == PART_NAMES
        for p in PART_NAMES:
            assert out["part_heatmaps"][p].shape == (batch, len(HAND_PARTS[p]), heat // 2, heat // 2)
            assert out["part_kp3d_norm"][p].shape == (batch, len(HAND_PARTS[p]), 3)


def test_registry():
    assert "pose3dnet" in list_models()
    assert isinstance(create_model("pose3dnet", cascade=True, **TINY), Pose3DNet)
    with pytest.raises(KeyError):
        create_model("no_such_model")


@pytest.mark.parametrize("cascade", [False, True])
def test_output_shapes_tiny(cascade):
    model = create_model("pose3dnet", cascade=cascade, **TINY).eval()
    with torch.no_grad():
        _check_outputs(model(torch.randn(3, 3, 32, 32)), 3, 8, cascade)


def test_output_shapes_paper_size():
    torch.manual_seed(0)
    for cascade in (False, True):
        model = Pose3DNet(cascade=cascade).eval()
        with torch.no_grad():
            _check_outputs(model(torch.randn(1, 3, 256, 256)), 1, 64, cascade)


def test_parameter_counts_differ_and_bad_size_rejected():
    count = lambda m: sum(p.numel() for p in m.parameters())
    assert count(Pose3DNet(cascade=True, **TINY)) > count(Pose3DNet(cascade=False, **TINY))
    with pytest.raises(ValueError):
        Pose3DNet(cascade=False, input_size=40, hourglass_depth=2)  # 10 is not divisible by 4


@pytest.mark.parametrize("cascade", [False, True])
def test_learns_fixed_batch(cascade):
    torch.manual_seed(0)
    model = Pose3DNet(cascade=cascade, **TINY)
    images = torch.randn(8, 3, 32, 32)
    target_heatmaps = torch.rand(8, 21, 8, 8) * 0.1
    target_joints = torch.randn(8, 21, 3)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    history = []
    for _ in range(120):
        terms = pose3d_total_loss(model(images), target_heatmaps, target_joints, use_bone_loss=True)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        history.append({k: v.item() for k, v in terms.items()})
    final = {k: sum(h[k] for h in history[-10:]) / 10 for k in history[0]}
    assert final["loss"] < 0.5 * history[0]["loss"]
    assert final["loss_pr"] < 0.5 * history[0]["loss_pr"]  # the 3D regression itself learns
