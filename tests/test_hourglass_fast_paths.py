"""The hourglass's inference-only max-pool and upsample-add give exactly the standard operators'
values in every layout, and training and export keep the standard operators."""

from __future__ import annotations

import warnings

import pytest
import torch
import torch.nn.functional as F

from handkit.models.hourglass import max_pool2x2, upsample_add
from handkit.models.pose3dnet import Pose3DNet

LAYOUTS = [torch.contiguous_format, torch.channels_last]


@pytest.mark.parametrize("memory_format", LAYOUTS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
@pytest.mark.parametrize("size", [(8, 8), (6, 10), (7, 9)])
def test_max_pool2x2_equals_max_pool2d(memory_format, dtype, size):
    x = torch.randn(2, 5, *size, dtype=dtype).contiguous(memory_format=memory_format)
    x[0, 0, 0, :2] = torch.nan  # NaN propagates as in max_pool2d
    with torch.no_grad():
        assert torch.equal(max_pool2x2(x).nan_to_num(7.0), F.max_pool2d(x, 2).nan_to_num(7.0))


@pytest.mark.parametrize("memory_format", LAYOUTS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_upsample_add_equals_interpolate_plus_add(memory_format, dtype):
    x = torch.randn(2, 6, 8, 12, dtype=dtype).contiguous(memory_format=memory_format)
    low = torch.randn(2, 6, 4, 6, dtype=dtype).contiguous(memory_format=memory_format)
    with torch.no_grad():
        fast = upsample_add(x, low)
        assert torch.equal(fast, x + F.interpolate(low, size=(8, 12), mode="nearest"))
        odd = torch.randn(2, 6, 9, 12, dtype=dtype)  # not twice low: the interpolate form
        assert torch.equal(upsample_add(odd, low), odd + F.interpolate(low, size=(9, 12), mode="nearest"))


def test_with_autograd_both_are_the_standard_operators():
    x = torch.randn(1, 3, 8, 8, requires_grad=True)
    low = torch.randn(1, 3, 4, 4, requires_grad=True)
    (max_pool2x2(x).sum() + upsample_add(x, low).square().sum()).backward()
    assert max_pool2x2(x).grad_fn.name().startswith("MaxPool2DWithIndicesBackward")
    assert upsample_add(x, low).grad_fn.name().startswith("AddBackward")
    assert "UpsampleNearest" in upsample_add(x, low).grad_fn.next_functions[1][0].name()


def test_pose_net_gives_the_same_outputs_with_and_without_autograd_and_traces_standard_ops():
    torch.manual_seed(0)
    net = Pose3DNet(cascade=True, channels=16, hourglass_depth=2, input_size=32, part_channels=8,
                    fc_hidden=16, fc_grid=2).eval()
    x = torch.randn(2, 3, 32, 32)
    for memory_format in LAYOUTS:
        net = net.to(memory_format=memory_format)
        xin = x.contiguous(memory_format=memory_format)
        with torch.enable_grad():
            slow = net(xin)
        with torch.inference_mode():
            fast = net(xin)
        assert torch.equal(fast["kp3d_norm"], slow["kp3d_norm"].detach())
        for a, b in zip(fast["heatmaps"], slow["heatmaps"]):
            assert torch.equal(a, b.detach())
    class Joints(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.net = net.to(memory_format=torch.contiguous_format)

        def forward(self, t):
            return self.net(t)["kp3d_norm"]

    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit.trace's deprecation notice
        graph = str(torch.jit.trace(Joints(), x, check_trace=False).inlined_graph)
    assert "aten::max_pool2d" in graph and "aten::upsample_nearest2d" in graph
    assert "aten::maximum" not in graph
