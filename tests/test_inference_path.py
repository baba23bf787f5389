"""Inference paths (handkit.inference): BN folding keeps every network's outputs, bf16 casts once and
hands back float32, the depthwise upsampling runs its fp32 island, and bad settings name the key."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from handkit.checkpoints import model_from_config
from handkit.config import cpu_has_native_bf16
from handkit.inference import InferencePath, fold_batchnorm, inference_path
from handkit.models.necks import BilinearUpsample


def _flat(out) -> list[torch.Tensor]:
    if isinstance(out, torch.Tensor):
        return [out]
    return [t for v in (out.values() if isinstance(out, dict) else out) for t in _flat(v)]


def _randomise_batchnorm(net: nn.Module) -> None:
    """Running statistics and affine parameters away from the identity, so a wrong fold shows."""
    g = torch.Generator().manual_seed(0)
    for m in net.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.copy_(torch.rand(m.num_features, generator=g) - 0.5)
            m.running_var.copy_(0.5 + 1.5 * torch.rand(m.num_features, generator=g))
            m.weight.data.copy_(0.5 + torch.rand(m.num_features, generator=g))
            m.bias.data.copy_(0.4 * torch.rand(m.num_features, generator=g) - 0.2)


@pytest.mark.parametrize("experiment, min_folded", [
    ("det_centernet", 53), ("det_duhandlocnet", 77), ("pose3d_full", 65), ("cls_handclasnet", 0),
])
def test_fold_batchnorm_keeps_the_outputs(experiment, min_folded):
    torch.manual_seed(0)
    net = model_from_config([f"experiment={experiment}", "preset=cpu"]).eval()
    _randomise_batchnorm(net)
    size = net.input_size
    x = ({"rgb": torch.randn(2, 3, size, size), "depth": torch.randn(2, 1, size, size)}
         if experiment.startswith("cls") else torch.randn(2, 3, size, size))
    with torch.no_grad():
        before = _flat(net(x))
        bn_before = sum(type(m) is nn.BatchNorm2d for m in net.modules())
        folded = fold_batchnorm(net)
        after = _flat(net(x))
    # every conv -> BN pair folds (pose: the pre-activation BNs stay); timm's BatchNormAct2d never does
    assert folded >= min_folded
    assert sum(type(m) is nn.BatchNorm2d for m in net.modules()) == bn_before - folded
    for a, b in zip(before, after):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-4 * float(a.abs().max()))


def test_training_mode_batchnorm_is_not_folded():
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.BatchNorm2d(4)).train()
    assert fold_batchnorm(net) == 0 and isinstance(net[1], nn.BatchNorm2d)


@pytest.mark.skipif(not cpu_has_native_bf16(), reason="bf16 is emulated on this CPU")
def test_bf16_path_casts_once_and_returns_float32():
    torch.manual_seed(0)
    net = model_from_config(["experiment=pose3d_full", "preset=cpu"]).eval()
    x = torch.randn(2, 3, net.input_size, net.input_size)
    with torch.no_grad():
        ref = net(x)["kp3d_norm"]
        path = InferencePath("bf16", channels_last=True)
        path.prepare(net)
        out = path.run(net, x)
    assert all(p.dtype == torch.bfloat16 for p in net.parameters())
    assert out["kp3d_norm"].dtype == torch.float32 and out["heatmaps"][-1].dtype == torch.float32
    assert (out["kp3d_norm"] - ref).abs().max() < 0.05 * ref.abs().max()  # bf16 rounding, not a wrong graph


def test_depthwise_upsampling_runs_bf16_inputs_in_fp32():
    up = BilinearUpsample(8, 2)
    nn.init.normal_(up.weight)
    x = torch.randn(1, 8, 16, 16)
    with torch.no_grad():
        ref = up(x)
        low = up.to(torch.bfloat16)(x.bfloat16())
        with torch.autocast("cpu", dtype=torch.bfloat16):
            mixed = up.float()(x)
    assert ref.shape == (1, 8, 32, 32) and low.dtype == torch.bfloat16 and mixed.dtype == torch.bfloat16
    # bf16 rounding of the input and weight (bf16 module) and of the output; fp32 arithmetic between
    torch.testing.assert_close(low.float(), ref, rtol=3e-2, atol=3e-2)
    torch.testing.assert_close(mixed.float(), ref, rtol=1e-2, atol=3e-2)


def test_settings_resolve_and_bad_values_name_the_key():
    assert inference_path("auto", True).precision == ("bf16" if cpu_has_native_bf16() else "fp32")
    assert str(inference_path("fp32", False)) == "fp32"
    with pytest.raises(ValueError, match=r"pilot\.precision must be one of"):
        inference_path("fp16", True, "pilot")
    with pytest.raises(TypeError, match=r"inference\.channels_last must be true or false"):
        inference_path("fp32", "yes")
