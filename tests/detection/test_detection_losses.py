"""Detection losses (SPEC §2) on hand-made tensors."""

from __future__ import annotations

import math

import pytest
import torch

from handkit.codecs.centernet import encode_centernet_targets
from handkit.losses import (
    DETECTION_LOSS_WEIGHTS,
    biological_constraint_loss,
    body_heatmap_loss,
    center_focal_loss,
    detection_total_loss,
    offset_l1_loss,
    size_l1_loss,
)


def test_center_focal_loss_hand_value():
    # Y = sigmoid(logits) = 0.5, 0.5, 0.25 against targets 1 (positive), 0.5, 0; N = 1
    logits = torch.tensor([0.0, 0.0, math.log(1 / 3)]).view(1, 1, 1, 3)
    target = torch.tensor([1.0, 0.5, 0.0]).view(1, 1, 1, 3)
    expected = -(0.5**2 * math.log(0.5) + 0.5**4 * 0.5**2 * math.log(0.5) + 1 * 0.25**2 * math.log(0.75))
    assert float(center_focal_loss(logits, target)) == pytest.approx(expected, rel=1e-6)
    # normalised by the number of positives: duplicating the map along the batch keeps the value
    assert float(center_focal_loss(logits.repeat(2, 1, 1, 1), target.repeat(2, 1, 1, 1))) == pytest.approx(expected, rel=1e-6)
    # no positives: the plain (negative) sum
    neg_only = torch.zeros(1, 1, 1, 3)
    assert float(center_focal_loss(logits, neg_only)) == pytest.approx(
        -(2 * 0.25 * math.log(0.5) + 0.25**2 * math.log(0.75)), rel=1e-6
    )
    with pytest.raises(ValueError, match="logits"):
        center_focal_loss(logits, target[..., :2])


def test_size_and_offset_l1_gather_at_cells():
    pred = torch.arange(16, dtype=torch.float32).view(1, 2, 2, 4)  # channel 0: 0..7, channel 1: 8..15
    target = torch.tensor([[[1.0, 10.0], [0.0, 0.0], [100.0, 100.0]]])
    index = torch.tensor([[2, 5, 7]])
    mask = torch.tensor([[True, True, False]])
    # hand 0 at cell 2: pred (2, 10) -> |1| + |0|; hand 1 at cell 5: pred (5, 13) -> 5 + 13; N = 2
    assert float(size_l1_loss(pred, target, index, mask)) == pytest.approx((1 + 0 + 5 + 13) / 2)
    assert float(offset_l1_loss(pred, target, index, mask)) == pytest.approx((1 + 0 + 5 + 13) / 2)
    assert float(size_l1_loss(pred, target, index, torch.zeros_like(mask))) == 0.0


def test_body_heatmap_loss_hand_value():
    pred = torch.zeros(1, 2, 2, 2)
    target = torch.zeros(1, 2, 2, 2)
    target[0, 0, 0, 0] = 1.0
    target[0, 1] = 2.0
    # joint 0: mean (1, 0, 0, 0) = 0.25; joint 1: mean 4 = 4 -> 1/k sum = 2.125; joint 1 hidden -> 0.125
    assert float(body_heatmap_loss(pred, target)) == pytest.approx(2.125)
    assert float(body_heatmap_loss(pred, target, torch.tensor([[True, False]]))) == pytest.approx(0.125)


def _body_maps(points_px: dict[int, tuple[float, float]], hw: tuple[int, int], stride: int) -> torch.Tensor:
    """Sharp (value 1) body heatmaps whose soft-argmax is the heatmap cell of each given point."""
    maps = torch.zeros(1, 10, *hw)
    for j, (u, v) in points_px.items():
        maps[0, j, round((v + 0.5) / stride - 0.5), round((u + 0.5) / stride - 0.5)] = 1.0
    return maps


def test_biological_constraint_loss_hand_value():
    stride, hw = 4, (16, 16)
    # left elbow / wrist at heatmap cells (2, 2) / (2, 6) -> px (9.5, 9.5) / (9.5, 25.5);
    # r = 0.5 -> left hand point (9.5, 33.5)
    body = _body_maps({4: (9.5, 9.5), 6: (9.5, 25.5), 5: (41.5, 9.5), 7: (41.5, 25.5)}, hw, stride)
    for j in (0, 1, 2, 3, 8, 9):
        body[0, j, 0, 0] = 1.0
    center = torch.full((1, 1, *hw), -30.0)
    center[0, 0, 9, 3] = 30.0  # sharp peak at cell (x=3, y=9) -> (3.5 * 4, 9.5 * 4) = (14, 38) px
    index = torch.tensor([[9 * 16 + 3, 0]])
    loss = biological_constraint_loss(
        center, body, index, torch.zeros(1, 2, dtype=torch.long), torch.tensor([[0, 1]]),
        torch.tensor([[True, False]]), stride, fk_ratio=0.5, window=1, body_beta=100.0,
    )
    expected = math.hypot(14 - 9.5, 38 - 33.5) / (4 * math.hypot(16, 16))
    assert float(loss) == pytest.approx(expected, rel=1e-4)
    # a hand of unknown side is not counted
    none = biological_constraint_loss(
        center, body, index, torch.zeros(1, 2, dtype=torch.long), torch.tensor([[-1, 1]]),
        torch.tensor([[True, False]]), stride, fk_ratio=0.5, window=1, body_beta=100.0,
    )
    assert float(none) == 0.0


def test_biological_constraint_loss_gradients_reach_both_heatmaps():
    torch.manual_seed(0)
    center = torch.randn(2, 2, 8, 8, requires_grad=True)
    body = torch.randn(2, 10, 8, 8, requires_grad=True)
    index = torch.tensor([[10, 40], [20, 0]])
    loss = biological_constraint_loss(
        center, body, index, torch.tensor([[0, 1], [1, 0]]), torch.tensor([[0, 1], [1, 0]]),
        torch.tensor([[True, True], [True, False]]), 4, fk_ratio=0.3, window=2, body_beta=1.0,
    )
    loss.backward()
    assert center.grad.abs().sum() > 0 and body.grad.abs().sum() > 0
    assert torch.all(center.grad[1, 0] == 0)  # the masked hand's channel gets nothing


BODY = {"fk_ratio": 0.3, "window": 2, "body_beta": 100.0}


def test_detection_total_loss_sums_present_terms():
    torch.manual_seed(0)
    boxes = torch.tensor([[[4.0, 4.0, 20.0, 24.0]]])
    t = encode_centernet_targets(boxes, torch.zeros(1, 1, dtype=torch.long), torch.ones(1, 1, dtype=torch.bool), 1, (8, 8), 4)
    out = {k: torch.randn(1, c, 8, 8) for k, c in (("center", 1), ("size", 2), ("offset", 2))}
    terms = detection_total_loss(out, t)
    total = terms.pop("loss")
    assert set(terms) == {"loss_center", "loss_size", "loss_offset"}
    assert float(total) == pytest.approx(float(terms["loss_center"] + 0.1 * terms["loss_size"] + terms["loss_offset"]))
    out["corners"] = torch.randn(1, 4, 8, 8)
    out["body"] = torch.randn(1, 10, 8, 8)
    t.update(body_heatmaps=torch.zeros(1, 10, 8, 8), body_visible=torch.ones(1, 10, dtype=torch.bool),
             labels=torch.zeros(1, 1, dtype=torch.long), sides=torch.ones(1, 1, dtype=torch.long))
    weights = {"lambda_size": 1.0, "lambda_corner": 2.0, "lambda_bio": 3.0}
    with pytest.raises(ValueError, match="body settings"):
        detection_total_loss(out, t, weights)
    terms = detection_total_loss(out, t, weights, body=BODY)
    total = terms.pop("loss")
    assert set(terms) == {"loss_center", "loss_size", "loss_offset", "loss_corner", "loss_body", "loss_bio"}
    lam = {**DETECTION_LOSS_WEIGHTS, **weights}
    expected = (terms["loss_center"] + terms["loss_size"] + terms["loss_offset"] + 2 * terms["loss_corner"]
                + lam["lambda_body"] * terms["loss_body"] + 3 * terms["loss_bio"])
    assert float(total) == pytest.approx(float(expected))
    assert float(terms["loss_bio"]) > 0
    with pytest.raises(ValueError, match="lambda_hm"):
        detection_total_loss(out, t, {"lambda_hm": 1.0})
