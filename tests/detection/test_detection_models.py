"""Detector networks: output contract, training-only corner head, ONNX export, learning on a
fixed synthetic batch, and the paper-size build."""

from __future__ import annotations

import io

import onnx
import onnxruntime as ort
import pytest
import torch
from torch import nn

from handkit.codecs.centernet import decode_centernet, encode_centernet_targets
from handkit.codecs.heatmap import encode_heatmaps
from handkit.losses import detection_total_loss
from handkit.models import create_model, list_models
from handkit.models.backbones import DLA34_CHANNELS, RESNET_CHANNELS, DLA34Features, ResNetC5, scaled_channels

DETECTORS = ("centernet", "handdetnet", "duhandlocnet")
TINY = {"width": 0.25, "head_channels": 16, "input_size": 64}
#: the FK and handedness settings have no code defaults (conf/model/duhandlocnet.yaml holds them)
TINY_BODY = {"body_backbone": "resnet18", "body_width": 0.25, "body_channels": 16,
             "fk_ratio": 0.3, "gate_px": 64.0, "body_beta": 100.0}


def tiny(name: str, **kwargs) -> nn.Module:
    torch.manual_seed(0)
    extra = TINY_BODY if name == "duhandlocnet" else {}
    return create_model(name, **TINY, **extra, **kwargs)


def test_detectors_registered():
    assert set(DETECTORS) <= set(list_models())


@pytest.mark.parametrize("name", DETECTORS)
@pytest.mark.parametrize("num_classes", [1, 2])
def test_output_contract(name, num_classes):
    model = tiny(name, num_classes=num_classes)
    assert model.stride == 4
    out = model(torch.randn(2, 3, 64, 96))
    expected = {"center": num_classes, "size": 2, "offset": 2}
    if name == "handdetnet":
        expected["corners"] = 4
    if name == "duhandlocnet":
        expected["body"] = 10
    assert {k: tuple(v.shape) for k, v in out.items()} == {k: (2, c, 16, 24) for k, c in expected.items()}
    model.eval()
    with torch.no_grad():
        dets = model.decode(model(torch.randn(1, 3, 64, 64)), k=7)
    assert dets["boxes"].shape == (1, 7, 4) and dets["scores"].shape == (1, 7)
    assert dets["classes"].shape == (1, 7) and dets["centers"].shape == (1, 7, 2)
    if name == "duhandlocnet":
        assert dets["hand_points"].shape == (1, 2, 2) and dets["body_points"].shape == (1, 10, 2)
        assert dets["sides"].shape == (1, 7) and set(dets["sides"].unique().tolist()) <= {-1, 0, 1}


def test_bad_images_raise():
    model = tiny("centernet")
    with pytest.raises(ValueError, match="images"):
        model(torch.randn(1, 3, 60, 64))
    with pytest.raises(ValueError, match="input_size"):
        create_model("centernet", width=0.25, input_size=100)


def test_center_head_prior_bias():
    model = tiny("handdetnet")
    assert torch.allclose(model.center_head[-1].bias, torch.tensor(-2.19))
    assert torch.allclose(model.corner_head[-1].bias, torch.tensor(-2.19))
    assert torch.all(model.size_head[-1].bias == 0)


def test_corner_head_runs_in_training_only():
    model = tiny("handdetnet")
    calls = []
    model.corner_head.register_forward_hook(lambda *_: calls.append(1))
    model.train()(torch.randn(1, 3, 64, 64))
    assert calls == [1]
    model.eval()
    with torch.no_grad():
        out = model(torch.randn(1, 3, 64, 64))
    assert calls == [1] and "corners" not in out


class _Exported(nn.Module):
    """A detector plus its decoding, as exported for inference."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, images):
        out = self.model(images)
        dets = self.model.decode(out, k=10)
        return out["center"], out["size"], out["offset"], dets["boxes"], dets["scores"], dets["classes"]


def _export(module: nn.Module, args: tuple) -> bytes:
    """ONNX bytes of ``module`` in eval mode (the exporter restores the wrapper's mode afterwards,
    recursively, so the wrapper itself must be in eval mode)."""
    f = io.BytesIO()
    torch.onnx.export(module.eval(), args, f, dynamo=False, opset_version=17)
    return f.getvalue()


def _conv_count(onnx_bytes: bytes) -> int:
    return sum(n.op_type == "Conv" for n in onnx.load_from_string(onnx_bytes).graph.node)


def test_exported_handdetnet_has_no_corner_ops_and_matches_torch():
    x = torch.randn(1, 3, 64, 64)
    hand = tiny("handdetnet").eval()
    base = tiny("centernet").eval()
    graph = _export(_Exported(hand), (x,))
    # the same network without a corner head has exactly as many convolutions
    assert _conv_count(graph) == _conv_count(_export(_Exported(base), (x,)))
    assert not any("corner" in i.name for i in onnx.load_from_string(graph).graph.initializer)
    session = ort.InferenceSession(graph, providers=["CPUExecutionProvider"])
    got = session.run(None, {session.get_inputs()[0].name: x.numpy()})
    with torch.no_grad():
        ref = _Exported(hand)(x)
    assert not hand.training
    for a, b in zip(got[:3], ref[:3]):  # the raw maps; decoding of near-tied untrained maps may reorder
        assert torch.allclose(torch.from_numpy(a), b, atol=1e-4)


class _Decoder(nn.Module):
    def forward(self, center, size, offset):
        d = decode_centernet(center, size, offset, 4, k=5)
        return d["boxes"], d["scores"], d["classes"], d["centers"]


def test_decode_exports_to_onnx_exactly():
    torch.manual_seed(0)
    center, size, offset = torch.randn(2, 2, 16, 16) * 3, torch.rand(2, 2, 16, 16) * 8, torch.rand(2, 2, 16, 16)
    graph = _export(_Decoder(), (center, size, offset))
    session = ort.InferenceSession(graph, providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    got = session.run(None, dict(zip(names, (center.numpy(), size.numpy(), offset.numpy()))))
    for a, b in zip(got, _Decoder()(center, size, offset)):
        assert torch.allclose(torch.from_numpy(a).to(b.dtype), b, atol=1e-5)


def synthetic_batch(num_classes: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """4 images 64x64: bright squares (hands) on a dark background, with body keypoints whose FK
    hand points (r = 0.3) sit at the hand centers."""
    g = torch.Generator().manual_seed(1)
    images = torch.full((4, 3, 64, 64), -1.0)
    boxes = torch.zeros(4, 2, 4)
    for b in range(4):
        for m in range(2):
            s = int(torch.randint(10, 18, (1,), generator=g))
            x0 = int(torch.randint(0, 12, (1,), generator=g)) + 32 * m
            y0 = int(torch.randint(0, 64 - s, (1,), generator=g))
            images[b, :, y0:y0 + s, x0:x0 + s] = 1.0
            boxes[b, m] = torch.tensor([x0, y0, x0 + s, y0 + s], dtype=torch.float32)
    sides = torch.tensor([[0, 1]] * 4)  # the image-left square is the left hand
    labels = sides if num_classes == 2 else torch.zeros_like(sides)
    valid = torch.ones(4, 2, dtype=torch.bool)
    targets = encode_centernet_targets(boxes, labels, valid, num_classes, (16, 16), 4)
    centers = (boxes[..., :2] + boxes[..., 2:]) / 2
    body = torch.full((4, 10, 2), 32.0)
    for side, (wrist, elbow) in enumerate([(6, 4), (7, 5)]):
        elbow_px = centers[:, side] + torch.tensor([0.0, 12.0])
        body[:, elbow] = elbow_px
        body[:, wrist] = (centers[:, side] + 0.3 * elbow_px) / 1.3
    visible = torch.ones(4, 10, dtype=torch.bool)
    targets.update(
        body_heatmaps=encode_heatmaps(body, visible, (16, 16), 4, sigma=1.0), body_visible=visible,
        labels=labels, sides=sides,
    )
    return images, targets


def body_settings(model: nn.Module) -> dict[str, float] | None:
    """detection_total_loss's body settings of a DuHandLocNet (None for the other detectors)."""
    if not hasattr(model, "body_net"):
        return None
    return {"fk_ratio": model.fk_ratio, "window": 2, "body_beta": model.body_beta}


@pytest.mark.parametrize("name,num_classes", [("centernet", 1), ("handdetnet", 1), ("duhandlocnet", 2)])
def test_training_steps_reduce_total_loss(name, num_classes):
    images, targets = synthetic_batch(num_classes)
    model = tiny(name, num_classes=num_classes).train()
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(25):
        terms = detection_total_loss(model(images), targets, body=body_settings(model))
        total = terms["loss"]
        opt.zero_grad()
        total.backward()
        opt.step()
        losses.append(float(total))
        if len(losses) == 1:
            first = {k: float(v) for k, v in terms.items()}
    if name == "handdetnet":
        assert "loss_corner" in terms
    if name == "duhandlocnet":
        assert {"loss_body", "loss_bio"} <= set(terms)
        assert float(terms["loss_bio"]) < 0.5 * first["loss_bio"]
    assert sum(losses[-3:]) / 3 < 0.5 * losses[0], losses


def test_bio_loss_reaches_center_and_body_heads():
    images, targets = synthetic_batch(2)
    model = tiny("duhandlocnet", num_classes=2)
    terms = detection_total_loss(model(images), targets, body=body_settings(model))
    terms["loss_bio"].backward()
    assert model.center_head[-1].weight.grad.abs().sum() > 0
    assert model.body_net.head.final.weight.grad.abs().sum() > 0
    assert model.size_head[-1].weight.grad is None  # L_b does not touch the regression heads


def test_paper_preset_builds():
    features = DLA34Features(width=1.0)
    assert features.channels == (64, 128, 256, 512)
    model = create_model("duhandlocnet", num_classes=2, input_size=512, fk_ratio=0.3, gate_px=64.0, body_beta=100.0)
    assert model.neck.out_channels == 64 and model.body_net.backbone.channels == 2048
    assert model.center_head[0].out_channels == 256 and model.body_net.head.final.in_channels == 256


def test_backbones_load_local_weights(tmp_path):
    import timm

    torch.manual_seed(0)
    dla = timm.create_model("dla34", channels=scaled_channels(DLA34_CHANNELS, 0.25))
    torch.save(dla.state_dict(), tmp_path / "dla.pth")
    loaded = DLA34Features(0.25, weights=str(tmp_path / "dla.pth"))
    assert torch.equal(loaded.body.level5.tree2.conv2.weight, dla.level5.tree2.conv2.weight)
    resnet = timm.create_model("resnet18", channels=scaled_channels(RESNET_CHANNELS, 0.25), stem_width=16)
    torch.save(resnet.state_dict(), tmp_path / "resnet.pth")
    loaded = ResNetC5("resnet18", 0.25, weights=str(tmp_path / "resnet.pth"))
    assert torch.equal(loaded.body.layer4[1].conv2.weight, resnet.layer4[1].conv2.weight)
    with pytest.raises(FileNotFoundError, match="weights"):
        DLA34Features(0.25, weights=str(tmp_path / "missing.pth"))


@pytest.mark.slow
def test_paper_preset_forward_512():
    model = create_model("handdetnet", num_classes=2, input_size=512).eval()
    with torch.no_grad():
        out = model(torch.randn(1, 3, 512, 512))
    assert out["center"].shape == (1, 2, 128, 128) and "corners" not in out


def test_body_net_on_a_downscaled_image():
    model = tiny("duhandlocnet", num_classes=2, body_input_size=32).eval()
    assert model.body_stride == 8
    with torch.no_grad():
        out = model(torch.randn(2, 3, 64, 64))
    assert out["center"].shape == (2, 2, 16, 16) and out["body"].shape == (2, 10, 8, 8)
    # a body peak at body-heatmap cell (x, y) is input px (x + 0.5) * 8 - 0.5: the pooled image's
    # pixel centres composed with the body net's stride 4
    heat = torch.zeros(1, 10, 8, 8)
    heat[0, :, 5, 3] = 1.0
    dets = model.decode({k: v[:1] for k, v in out.items()} | {"body": heat}, k=3)
    torch.testing.assert_close(dets["body_points"][0], torch.tensor([[27.5, 43.5]]).expand(10, 2), atol=1e-2, rtol=0)
    # the losses take the body targets at the body resolution and stride
    images, targets = synthetic_batch(2)
    targets["body_heatmaps"] = torch.nn.functional.avg_pool2d(targets["body_heatmaps"], 2)  # (4, 10, 8, 8)
    terms = detection_total_loss(model.train()(images), targets, body={**body_settings(model), "body_stride": 8})
    assert torch.isfinite(terms["loss"]) and terms["loss_body"] > 0
    with pytest.raises(ValueError, match="body_input_size must be a multiple of 32 dividing input_size=64"):
        tiny("duhandlocnet", body_input_size=48)
