"""CenterNet codecs: radius rules, target encoding, peak decoding, soft-argmax, FK and handedness."""

from __future__ import annotations

import math

import pytest
import torch

from handkit.codecs.centernet import decode_centernet, encode_centernet_targets, gaussian_radius
from handkit.codecs.heatmap import (
    decode_heatmaps,
    encode_heatmaps,
    from_heatmap_coords,
    soft_argmax_2d,
    to_heatmap_coords,
    windowed_soft_argmax,
)
from handkit.models.body_fk import assign_handedness, fk_hand_points


def test_gaussian_radius_original_rule_hand_value():
    # 10 x 10 box, overlap 0.7: CenterNet's code takes (b + sqrt(b^2 - 4ac)) / 2 in every case;
    # the smallest is the "both corners outside" case a = 2.8, b = -28, c = -30.
    expected = (math.sqrt(28**2 + 4 * 2.8 * 30) - 28) / 2
    assert float(gaussian_radius(10, 10)) == pytest.approx(expected, rel=1e-6)
    assert expected == pytest.approx(2.7332, abs=1e-4)


def test_gaussian_radius_corrected_rule_hand_values():
    # square box s: the binding case is "both corners inside": (s - 2r)^2 = 0.7 s^2
    assert float(gaussian_radius(10, 10, rule="corrected")) == pytest.approx((10 - math.sqrt(70)) / 2, rel=1e-6)
    # 4 x 20: (4 - 2r)(20 - 2r) = 0.7 * 80  ->  r^2 - 12 r + 6 = 0
    assert float(gaussian_radius(4, 20, rule="corrected")) == pytest.approx(6 - math.sqrt(30), rel=1e-6)
    # IoU of the shrunk box at that radius is exactly the overlap
    r = float(gaussian_radius(4, 20, rule="corrected"))
    assert (4 - 2 * r) * (20 - 2 * r) / 80 == pytest.approx(0.7, rel=1e-5)


def test_gaussian_radius_rejects_unknown_rule():
    with pytest.raises(ValueError, match="rule"):
        gaussian_radius(4, 4, rule="cornernet")


def test_encode_targets_hand_values():
    boxes = torch.tensor([[[8.0, 8.0, 40.0, 32.0], [30.0, 40.0, 60.0, 62.0], [0.0, 0.0, 0.0, 0.0]]])
    labels = torch.tensor([[0, 1, 0]])
    valid = torch.tensor([[True, True, False]])
    t = encode_centernet_targets(boxes, labels, valid, 2, (16, 16), 4, radius_rule="original")
    # hand 0: cells (2, 2)-(10, 8): size 8 x 6, center (6, 5), offset 0; hand 1: size 7.5 x 5.5
    assert torch.equal(t["size"], torch.tensor([[[8.0, 6.0], [7.5, 5.5], [0.0, 0.0]]]))
    assert torch.equal(t["centers"], torch.tensor([[[6.0, 5.0], [11.25, 12.75], [0.0, 0.0]]]))
    assert torch.equal(t["offset"], torch.tensor([[[0.0, 0.0], [0.25, 0.75], [0.0, 0.0]]]))
    assert t["index"].tolist() == [[5 * 16 + 6, 12 * 16 + 11, 0]]
    assert t["mask"].tolist() == [[True, True, False]]
    # radius of hand 0, original rule on (h, w) = (6, 8): (sqrt(19.6^2 + 4 * 2.8 * 14.4) - 19.6) / 2
    # = 1.88, floored -> 1; sigma = (2 * 1 + 1) / 6
    assert float(gaussian_radius(6, 8)) == pytest.approx((math.sqrt(19.6**2 + 4 * 2.8 * 14.4) - 19.6) / 2, rel=1e-6)
    c0 = t["center"][0, 0]
    assert c0[5, 6] == 1.0
    assert c0[5, 7] == pytest.approx(math.exp(-1 / (2 * 0.25)))
    assert c0[4, 7] == pytest.approx(math.exp(-2 / (2 * 0.25)))
    assert c0[5, 8] == 0.0  # outside the (2r + 1)^2 window
    assert (c0 > 0).sum() == 9
    assert t["center"][0, 1, 12, 11] == 1.0 and t["center"][0, 0, 12, 11] == 0.0  # class channels
    # corners of hand 0 at cells (2, 2), (10, 2), (2, 8), (10, 8)
    for ch, (x, y) in enumerate([(2, 2), (10, 2), (2, 8), (10, 8)]):
        assert t["corners"][0, ch, y, x] == 1.0
    assert t["corners"].shape == (1, 4, 16, 16)
    # the corrected rule gives radius floor(0.56) = 0 for hand 0: a single-cell peak
    assert float(gaussian_radius(6, 8, rule="corrected")) == pytest.approx(0.5589, abs=1e-4)
    corrected = encode_centernet_targets(boxes, labels, valid, 2, (16, 16), 4, radius_rule="corrected")
    assert (corrected["center"][0, 0] > 0).sum() == 1


def test_encode_targets_max_over_overlapping_hands():
    boxes = torch.tensor([[[0.0, 0.0, 40.0, 40.0], [8.0, 0.0, 48.0, 40.0]]])
    t = encode_centernet_targets(boxes, torch.zeros(1, 2, dtype=torch.long), torch.ones(1, 2, dtype=torch.bool), 1, (16, 16), 4)
    single = encode_centernet_targets(boxes[:, :1], torch.zeros(1, 1, dtype=torch.long), torch.ones(1, 1, dtype=torch.bool), 1, (16, 16), 4)
    other = encode_centernet_targets(boxes[:, 1:], torch.zeros(1, 1, dtype=torch.long), torch.ones(1, 1, dtype=torch.bool), 1, (16, 16), 4)
    assert torch.equal(t["center"], torch.maximum(single["center"], other["center"]))


def test_encode_targets_ignores_invalid_nan_boxes():
    boxes = torch.tensor([[[4.0, 4.0, 20.0, 20.0], [float("nan"), 0.0, float("nan"), 5.0]]])
    t = encode_centernet_targets(boxes, torch.tensor([[0, -1]]), torch.tensor([[True, False]]), 1, (8, 8), 4)
    assert t["mask"].tolist() == [[True, False]]
    for key in ("center", "corners", "size", "offset", "centers"):
        assert torch.isfinite(t[key]).all(), key
    assert torch.equal(t["size"][0, 1], torch.zeros(2)) and t["index"][0, 1] == 0


def test_encode_targets_rejects_bad_labels_and_shapes():
    boxes = torch.tensor([[[0.0, 0.0, 8.0, 8.0]]])
    with pytest.raises(ValueError, match="labels"):
        encode_centernet_targets(boxes, torch.tensor([[2]]), torch.tensor([[True]]), 2, (4, 4), 4)
    with pytest.raises(ValueError, match="boxes"):
        encode_centernet_targets(boxes[0], torch.tensor([[0]]), torch.tensor([[True]]), 1, (4, 4), 4)


def test_decode_hand_built_maps_exact_boxes():
    center = torch.zeros(1, 2, 8, 8)
    center[0, 0, 3, 2] = 0.9  # peak, class 0
    center[0, 0, 3, 3] = 0.5  # its neighbour: suppressed by the 3x3 max-pool
    center[0, 1, 5, 6] = 0.6  # peak, class 1
    size = torch.zeros(1, 2, 8, 8)
    offset = torch.zeros(1, 2, 8, 8)
    size[0, :, 3, 2] = torch.tensor([4.0, 2.0])
    offset[0, :, 3, 2] = torch.tensor([0.5, 0.25])
    size[0, :, 5, 6] = torch.tensor([2.0, 6.0])
    offset[0, :, 5, 6] = torch.tensor([0.0, 0.5])
    d = decode_centernet(center, size, offset, stride=4, k=3, from_logits=False)
    # (x + ox -+ w/2, y + oy -+ h/2) * 4: (2.5 -+ 2, 3.25 -+ 1) * 4 and (6 -+ 1, 5.5 -+ 3) * 4
    assert torch.equal(d["boxes"][0, :2], torch.tensor([[2.0, 9.0, 18.0, 17.0], [20.0, 10.0, 28.0, 34.0]]))
    assert torch.equal(d["centers"][0, :2], torch.tensor([[10.0, 13.0], [24.0, 22.0]]))
    assert d["scores"][0].tolist() == pytest.approx([0.9, 0.6, 0.0])
    assert d["classes"][0, :2].tolist() == [0, 1]
    logits = decode_centernet(torch.logit(center.clamp(1e-6, 1 - 1e-6)), size, offset, 4, k=2)
    assert torch.allclose(logits["boxes"], d["boxes"][:, :2])
    assert logits["scores"][0].tolist() == pytest.approx([0.9, 0.6], abs=1e-6)


def test_encode_decode_round_trip_recovers_boxes():
    boxes = torch.tensor([
        [[5.0, 6.0, 29.0, 25.0], [36.0, 30.0, 58.0, 61.0], [0.0, 0.0, 0.0, 0.0]],
        [[10.5, 40.25, 30.0, 52.0], [40.0, 3.0, 47.0, 19.5], [20.0, 20.0, 44.0, 36.0]],
    ])
    labels = torch.tensor([[0, 1, 0], [1, 0, 1]])
    valid = torch.tensor([[True, True, False], [True, True, True]])
    t = encode_centernet_targets(boxes, labels, valid, 2, (16, 16), 4)
    size = torch.zeros(2, 2, 256).scatter(2, t["index"][:, None].expand(2, 2, 3), t["size"].transpose(1, 2))
    offset = torch.zeros(2, 2, 256).scatter(2, t["index"][:, None].expand(2, 2, 3), t["offset"].transpose(1, 2))
    d = decode_centernet(t["center"], size.view(2, 2, 16, 16), offset.view(2, 2, 16, 16), 4, k=3, from_logits=False)
    for b in range(2):
        n = int(valid[b].sum())
        assert torch.all(d["scores"][b, :n] == 1.0)
        got = d["boxes"][b, :n]
        got, gt = got[got[:, 0].argsort()], boxes[b][valid[b]]
        gt = gt[gt[:, 0].argsort()]
        assert torch.allclose(got, gt, atol=1e-5)
        gt_classes = labels[b][valid[b]][boxes[b][valid[b]][:, 0].argsort()]
        assert d["classes"][b, :n][d["boxes"][b, :n, 0].argsort()].tolist() == gt_classes.tolist()


def test_encode_heatmaps_peak_and_invisible():
    kp = torch.tensor([[[9.5, 5.5], [float("nan"), 0.0]]])
    hm = encode_heatmaps(kp, torch.tensor([[True, False]]), (8, 8), 4, sigma=1.0)
    # (9.5 + 0.5) / 4 - 0.5 = 2, (5.5 + 0.5) / 4 - 0.5 = 1
    assert hm[0, 0, 1, 2] == 1.0
    assert hm[0, 0, 1, 3] == pytest.approx(math.exp(-0.5))
    assert torch.all(hm[0, 1] == 0)
    assert torch.allclose(from_heatmap_coords(to_heatmap_coords(kp[0, :1], 4), 4), kp[0, :1])


def test_decode_heatmaps_inverts_encode_heatmaps():
    # keypoints on heatmap cells (3, 5) and (10, 7): input px (3 + 0.5) * 4 - 0.5 = 13.5, ...
    kp = torch.tensor([[[13.5, 21.5], [41.5, 29.5]]])
    hm = encode_heatmaps(kp, torch.ones(1, 2, dtype=torch.bool), (16, 16), 4, sigma=1.0)
    # a sharp softmax of a symmetric Gaussian away from the border is centred on it (a soft one, beta ~1,
    # is pulled to the map centre by the flat background: DuHandLocNet uses beta = 100)
    for beta in (50.0, 100.0):
        assert torch.allclose(decode_heatmaps(hm, 4, beta=beta), kp, atol=1e-3)


def test_soft_argmax_sharp_and_windowed():
    hm = torch.zeros(1, 2, 6, 8)
    hm[0, 0, 4, 5] = 1.0
    hm[0, 1, 1, 2] = 1.0
    assert torch.allclose(soft_argmax_2d(hm, beta=100.0), torch.tensor([[[5.0, 4.0], [2.0, 1.0]]]), atol=1e-4)
    # two equal cells -> the midpoint; beta = 0 -> the map centre
    two = torch.zeros(1, 1, 4, 4)
    two[0, 0, 1, 0] = two[0, 0, 1, 2] = 5.0
    assert torch.allclose(soft_argmax_2d(two, beta=10.0), torch.tensor([[[1.0, 1.0]]]), atol=1e-4)
    assert torch.allclose(soft_argmax_2d(two, beta=0.0), torch.tensor([[[1.5, 1.5]]]))
    # windowed: a strong peak outside the window is ignored; the window is clipped at the border
    logits = torch.zeros(1, 1, 6, 6)
    logits[0, 0, 0, 0] = 50.0
    logits[0, 0, 5, 5] = 100.0
    c = windowed_soft_argmax(logits, torch.tensor([[[1, 1]]]), torch.tensor([[0]]), radius=1)
    assert torch.allclose(c, torch.tensor([[[0.0, 0.0]]]), atol=1e-6)
    flat = windowed_soft_argmax(torch.zeros(1, 1, 6, 6), torch.tensor([[[0, 0]]]), torch.tensor([[0]]), radius=1)
    assert torch.allclose(flat, torch.tensor([[[0.5, 0.5]]]))  # mean of the 4 in-map cells


def test_fk_hand_points_and_handedness():
    body = torch.zeros(1, 10, 2)
    body[0, 4] = torch.tensor([100.0, 100.0])  # left elbow
    body[0, 6] = torch.tensor([100.0, 200.0])  # left wrist
    body[0, 5] = torch.tensor([300.0, 100.0])  # right elbow
    body[0, 7] = torch.tensor([340.0, 130.0])  # right wrist
    fk = fk_hand_points(body, 0.3)
    assert torch.allclose(fk, torch.tensor([[[100.0, 230.0], [352.0, 139.0]]]))
    centers = torch.tensor([[[105.0, 228.0], [350.0, 150.0], [600.0, 600.0], [200.0, 180.0]]])
    class_sides = torch.tensor([[1, 0, 0, -1]])
    sides = assign_handedness(centers, class_sides, fk, gate_px=20.0)
    assert sides.tolist() == [[0, 1, 0, -1]]  # two gated by FK, two fall back to the class side
    missing = assign_handedness(centers, class_sides, torch.full((1, 2, 2), float("nan")), 20.0)
    assert missing.tolist() == class_sides.tolist()
