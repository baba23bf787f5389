"""HandClasNet (SPEC §5): product fusion, the depth-gated crop on a hand-built RGB-D frame, and a
small two-stream model that learns."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from handkit.data.gesture_crop import depth_input, enlarged_box, gesture_crop, hand_median_depth
from handkit.losses import gesture_classification_loss
from handkit.models import create_model, list_models
from handkit.models.handclasnet import product_fusion


def test_fused_probability_is_the_renormalised_product():
    torch.manual_seed(0)
    logits = {"rgb": torch.randn(4, 7) * 3, "depth": torch.randn(4, 7) * 3}
    p = F.softmax(logits["rgb"], -1) * F.softmax(logits["depth"], -1)
    torch.testing.assert_close(product_fusion(logits).exp(), p / p.sum(-1, keepdim=True), atol=1e-6, rtol=0)
    # the log-space fusion does not underflow where the plain product would
    tiny = {"rgb": torch.tensor([[0.0, -200.0, -200.0]]), "depth": torch.tensor([[-200.0, 0.0, -200.0]])}
    fused = product_fusion(tiny).exp()
    assert torch.isfinite(fused).all() and fused.sum() == pytest.approx(1.0)
    assert fused[0, 0] == pytest.approx(0.5) and fused[0, 1] == pytest.approx(0.5)


def test_gesture_crop_gates_the_background_on_a_hand_built_frame():
    rgb = np.full((40, 60, 3), 200, np.uint8)
    depth = np.full((40, 60), 2000, np.uint16)  # background wall at 2 m
    depth[10:20, 20:30] = 600  # the hand at 0.6 m, with its colour
    rgb[10:20, 20:30] = (10, 20, 30)
    depth[12, 22] = 0  # one invalid depth pixel on the hand
    depth[11, 21] = 640  # within the gate (600 +- 100 mm)
    depth[18, 28] = 760  # beyond it: a sleeve 16 cm behind
    # box (20, 10) - (29, 19) + 5 px margin -> the pixels whose centres lie inside: x 15..34, y 5..24
    assert enlarged_box(np.array([20.0, 10.0, 29.0, 19.0]), 5.0, 60, 40) == (15, 5, 35, 25)
    crop = gesture_crop(rgb, depth, np.array([20.0, 10.0, 29.0, 19.0]), size=20, margin_px=5.0, gate_mm=200.0)
    # the wall fills 3/4 of the grown box, but the hand is the nearest surface: its median, not the box's
    assert crop.median_mm == 600.0 and not crop.hand[0, 0] and (crop.rgb[0, 0] == 0).all()
    # near surface (5th percentile of the valid depths) 600; within 200 mm behind it: 10 x 600, 5 x 640
    box_depths = np.r_[[0.0] * 3, [2000.0] * 30, [600.0] * 10, [640.0] * 5, [900.0] * 2]
    assert hand_median_depth(box_depths, 200.0) == 600.0
    crop = gesture_crop(rgb, depth, np.array([20.0, 10.0, 29.0, 19.0]), size=10, margin_px=0.5, gate_mm=200.0)
    # a tight box: pixels x 20..29, y 10..19 (10 x 10 at size 10: no resampling)
    assert crop.median_mm == 600.0 and crop.rgb.shape == (10, 10, 3)
    gx, gy = lambda x: x - 20, lambda y: y - 10
    assert crop.hand[gy(11), gx(21)] and crop.depth[gy(11), gx(21)] == 640.0
    assert not crop.hand[gy(18), gx(28)] and crop.depth[gy(18), gx(28)] == 0.0 and (crop.rgb[gy(18), gx(28)] == 0).all()
    assert not crop.hand[gy(12), gx(22)]  # invalid depth is not the hand
    assert (crop.rgb[gy(15), gx(25)] == (10, 20, 30)).all() and crop.depth[gy(15), gx(25)] == 600.0
    x = depth_input(crop, 200.0)
    assert x.shape == (1, 10, 10) and x[0, gy(11), gx(21)] == pytest.approx(0.4) and x[0, gy(18), gx(28)] == 1.0
    assert x[0, gy(15), gx(25)] == 0.0 and x[0, gy(12), gx(22)] == 1.0  # at the median 0; invalid: off the hand
    big = gesture_crop(rgb, depth, np.array([20.0, 10.0, 29.0, 19.0]), size=20, margin_px=0.5, gate_mm=200.0)
    assert big.depth.shape == (20, 20) and set(np.unique(big.depth)) <= {0.0, 600.0, 640.0}  # nearest: no mixed depth
    no_depth = gesture_crop(rgb, None, np.array([20.0, 10.0, 29.0, 19.0]), 20, 0.5)
    assert no_depth.hand.all() and not no_depth.depth.any() and np.isnan(no_depth.median_mm)
    with pytest.raises(ValueError, match="outside"):
        gesture_crop(rgb, depth, np.array([100.0, 100.0, 120.0, 120.0]), 20)


@pytest.mark.parametrize("streams", [("rgb",), ("depth",), ("rgb", "depth")])
def test_small_handclasnet_learns_a_fixed_batch(streams):
    """Each stream configuration fits 3 synthetic classes (a bright blob left / right / top)."""
    assert "handclasnet" in list_models()
    torch.manual_seed(0)
    model = create_model("handclasnet", num_classes=3, streams=streams, backbone="efficientnet_b0", input_size=32,
                         drop_rate=0.0)
    labels = torch.arange(12) % 3
    rgb = torch.rand(12, 3, 32, 32) * 0.2
    for i, c in enumerate(labels):
        sl = [(slice(8, 24), slice(0, 12)), (slice(8, 24), slice(20, 32)), (slice(0, 12), slice(8, 24))][c]
        rgb[i, :, sl[0], sl[1]] += 1.0
    batch = {"rgb": rgb, "depth": rgb.mean(1, keepdim=True)}
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        terms = gesture_classification_loss(model(batch), labels)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        losses.append(float(terms["loss"]))
    assert set(terms) == {"loss", *(f"loss_{s}" for s in streams)}
    assert np.mean(losses[-3:]) < 0.3 * losses[0], losses
    with torch.no_grad():  # BatchNorm statistics of the trained weights (30 steps leave them lagging), then eval
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.reset_running_stats()
                m.momentum = None  # cumulative average
        for _ in range(3):
            model(batch)
        model.eval()
        acc = (model(batch)["log_prob"].argmax(-1) == labels).float().mean()
    assert acc >= 0.75  # chance is 1/3
    joint = gesture_classification_loss(model(batch), labels, joint=True)
    assert set(joint) == {"loss", "loss_fused"} and torch.isfinite(joint["loss"])


def test_handclasnet_checks_its_inputs():
    with pytest.raises(ValueError, match="streams"):
        create_model("handclasnet", num_classes=3, streams=("rgb", "ir"), backbone="efficientnet_b0", input_size=32)
    model = create_model("handclasnet", num_classes=3, streams=("depth",), backbone="efficientnet_b0", input_size=32)
    with pytest.raises(ValueError, match=r"'depth' must be \(B, 1, H, W\)"):
        model({"depth": torch.zeros(1, 3, 32, 32)})


@pytest.mark.slow
def test_paper_size_handclasnet_b5_runs_forward_and_backward():
    model = create_model("handclasnet", num_classes=33, backbone="efficientnet_b5", input_size=112)
    out = model({"rgb": torch.randn(2, 3, 112, 112), "depth": torch.randn(2, 1, 112, 112)})
    gesture_classification_loss(out, torch.tensor([0, 32]))["loss"].backward()
    assert out["log_prob"].shape == (2, 33)
