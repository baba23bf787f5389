"""DLA-up / IDA-up neck (CenterNet's DLASeg upsampling path) in plain convolutions.

Projection and aggregation nodes are conv3x3-BN-ReLU (CenterNet uses deformable convolutions
there); upsampling is a depthwise transposed convolution initialised to bilinear interpolation.
Input: the backbone pyramid at strides 4, 8, 16, 32; output: one stride-4 map.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def conv_bn_relu(in_channels: int, out_channels: int) -> nn.Sequential:
    """conv3x3 (no bias) - BatchNorm - ReLU, same spatial size."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
    )


class BilinearUpsample(nn.ConvTranspose2d):
    """Depthwise ConvTranspose2d upsampling (B, c, h, w) -> (B, c, h*factor, w*factor), weights
    initialised to the bilinear interpolation kernel (learnable).

    On the CPU a bf16 / fp16 input is upsampled in fp32 and cast back: oneDNN has no low-precision
    depthwise transposed convolution, and PyTorch's fallback takes ~9x the fp32 time (28.6 vs 3.2 ms
    for 64 channels at 128² -> 256², fp32 included; reports/perf.md). The weight stays the module's.
    """

    def __init__(self, channels: int, factor: int):
        if factor < 2 or factor % 2:
            raise ValueError(f"upsampling factor must be even, got {factor}")
        super().__init__(channels, channels, 2 * factor, stride=factor, padding=factor // 2, groups=channels,
                         bias=False)
        size = 2 * factor
        center = (size - 1) / 2
        taps = 1 - (torch.arange(size, dtype=torch.float32) - center).abs() / factor  # (size,)
        with torch.no_grad():
            self.weight.copy_((taps[:, None] * taps[None, :]).expand_as(self.weight))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        low_precision = x.dtype in (torch.bfloat16, torch.float16) or torch.is_autocast_enabled(x.device.type)
        if x.device.type != "cpu" or not low_precision:
            return super().forward(x)
        with torch.autocast("cpu", enabled=False):
            y = F.conv_transpose2d(x.float(), self.weight.float(), None, self.stride, self.padding,
                                   groups=self.groups)
        return y.to(x.dtype if x.dtype != torch.float32 else torch.get_autocast_dtype("cpu"))


def bilinear_upsample(channels: int, factor: int) -> nn.Module:
    """:class:`BilinearUpsample` by ``factor``; identity for factor 1."""
    return nn.Identity() if factor == 1 else BilinearUpsample(channels, factor)


class IDAUp(nn.Module):
    """Iterative deep aggregation onto the resolution of ``features[0]``.

    features[i] has ``in_channels[i]`` channels at ``up_factors[i]`` times coarser resolution than
    features[0] (which must already have ``out_channels``). Returns the running aggregates
    ``a_0 = f_0, a_i = node_i(up_i(proj_i(f_i)) + a_{i-1})``, all (B, out_channels, h_0, w_0).
    """

    def __init__(self, out_channels: int, in_channels: list[int], up_factors: list[int]):
        super().__init__()
        if in_channels[0] != out_channels or up_factors[0] != 1:
            raise ValueError(f"IDAUp: features[0] must have out_channels={out_channels} at factor 1, "
                             f"got {in_channels[0]} at {up_factors[0]}")
        self.proj = nn.ModuleList(conv_bn_relu(c, out_channels) for c in in_channels[1:])
        self.up = nn.ModuleList(bilinear_upsample(out_channels, f) for f in up_factors[1:])
        self.node = nn.ModuleList(conv_bn_relu(out_channels, out_channels) for _ in in_channels[1:])

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        out = [features[0]]
        for feat, proj, up, node in zip(features[1:], self.proj, self.up, self.node):
            out.append(node(up(proj(feat)) + out[-1]))
        return out


class DLAUp(nn.Module):
    """Hierarchical upsampling: IDA steps starting at the second-deepest level and moving one
    level finer each time; each step aggregates every coarser (already fused) level.

    channels: the pyramid widths, finest first, strides doubling. Returns one map per level,
    finest first: out[i] is (B, channels[i], h_i, w_i); out[-1] is the unchanged deepest level.
    """

    def __init__(self, channels: tuple[int, ...]):
        super().__init__()
        n = len(channels)
        in_channels, scales = list(channels), [2**i for i in range(n)]
        self.starts = list(range(n - 2, -1, -1))
        self.steps = nn.ModuleList()
        for s in self.starts:
            self.steps.append(IDAUp(channels[s], in_channels[s:], [f // scales[s] for f in scales[s:]]))
            in_channels[s + 1:] = [channels[s]] * (n - s - 1)
            scales[s + 1:] = [scales[s]] * (n - s - 1)

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        levels = list(features)
        out = [levels[-1]]
        for s, step in zip(self.starts, self.steps):
            levels[s:] = step(levels[s:])
            out.insert(0, levels[-1])
        return out


class DLANeck(nn.Module):
    """DLA-up then IDA-up over all but the deepest output: pyramid [(B, c_i, H/s_i, W/s_i)] with
    s = 4, 8, 16, 32 -> (B, channels[0], H/4, W/4)."""

    def __init__(self, channels: tuple[int, ...]):
        super().__init__()
        self.out_channels = channels[0]
        self.dla_up = DLAUp(channels)
        self.ida_up = IDAUp(channels[0], list(channels[:-1]), [2**i for i in range(len(channels) - 1)])

    def forward(self, features: list[torch.Tensor]) -> torch.Tensor:
        return self.ida_up(self.dla_up(features)[:-1])[-1]
