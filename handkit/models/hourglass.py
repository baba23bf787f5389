"""Residual block and stacked hourglass network (Newell, Yang, Deng, ECCV 2016).

Pre-activation bottleneck residual (BN-ReLU-conv1x1-BN-ReLU-conv3x3-BN-ReLU-conv1x1, 1x1
projection on the skip when widths differ); recursive hourglass (max-pool down, nearest up, a
residual skip at each scale); stacked network with a stride-4 stem and intermediate supervision.
The max-pool and the upsample-add have inference-only formulations (:func:`max_pool2x2`,
:func:`upsample_add`) that give the same values faster on CPU; training runs the standard ones.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def _fast_path() -> bool:
    """True where an inference-only formulation may replace the autograd one: no autograd, no
    tracing / ONNX export (the exported graph keeps the standard operators)."""
    return not (torch.is_grad_enabled() or torch.jit.is_tracing() or torch.onnx.is_in_onnx_export())


def max_pool2x2(x: torch.Tensor) -> torch.Tensor:
    """2x2 max-pool, stride 2: (B, C, h, w) -> (B, C, h/2, w/2), ``F.max_pool2d(x, 2)``'s values.

    Without autograd on an NCHW tensor of even size it is the maximum of the four strided 2x2
    phases, 4-5x faster on CPU than ``max_pool2d``'s NCHW kernel (about 2 against 0.5 ms for
    128x64x64 on 2 cores); with autograd (training keeps its gradient routing) and in NHWC, where
    ``max_pool2d`` is already fast, it is ``max_pool2d``.
    """
    if _fast_path() and x.is_contiguous() and x.shape[-2] % 2 == 0 and x.shape[-1] % 2 == 0:
        return torch.maximum(torch.maximum(x[..., ::2, ::2], x[..., 1::2, ::2]),
                             torch.maximum(x[..., ::2, 1::2], x[..., 1::2, 1::2]))
    return F.max_pool2d(x, 2)


class MaxPool2x2(nn.Module):
    """:func:`max_pool2x2` as a module (for ``nn.Sequential``)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return max_pool2x2(x)


def upsample_add(x: torch.Tensor, low: torch.Tensor) -> torch.Tensor:
    """``x + nearest-upsample(low)`` for x (B, C, 2h, 2w), low (B, C, h, w), the same values either way.

    Without autograd it is one broadcast add over x viewed as 2x2 blocks (NCHW or NHWC), 2-25x
    faster on CPU than ``interpolate`` + add (6.6 against 2.2 ms NCHW, 5.8 against 0.23 ms NHWC for
    256x64x64); with autograd it is ``interpolate`` + add, whose gradient summation order training
    keeps.
    """
    b, c, h, w = low.shape
    if _fast_path() and x.shape == (b, c, 2 * h, 2 * w):
        if x.is_contiguous():
            return (x.view(b, c, h, 2, w, 2) + low.reshape(b, c, h, 1, w, 1)).view(x.shape)
        if x.is_contiguous(memory_format=torch.channels_last):
            blocks = x.permute(0, 2, 3, 1).view(b, h, 2, w, 2, c) + low.permute(0, 2, 3, 1).reshape(b, h, 1, w, 1, c)
            return blocks.view(b, 2 * h, 2 * w, c).permute(0, 3, 1, 2)
    return x + F.interpolate(low, size=x.shape[-2:], mode="nearest")


class Residual(nn.Module):
    """Bottleneck residual module: (B, in_ch, h, w) -> (B, out_ch, h, w)."""

    def __init__(self, in_ch: int, out_ch: int):
        super().__init__()
        mid = max(out_ch // 2, 1)
        self.body = nn.Sequential(
            nn.BatchNorm2d(in_ch),
            nn.ReLU(inplace=True),
            nn.Conv2d(in_ch, mid, 1),
            nn.BatchNorm2d(mid),
            nn.ReLU(inplace=True),
            nn.Conv2d(mid, mid, 3, padding=1),
            nn.BatchNorm2d(mid),
            nn.ReLU(inplace=True),
            nn.Conv2d(mid, out_ch, 1),
        )
        self.skip = nn.Identity() if in_ch == out_ch else nn.Conv2d(in_ch, out_ch, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x) + self.skip(x)


class Hourglass(nn.Module):
    """One hourglass of ``depth`` down/up levels: (B, C, h, w) -> (B, C, h, w); h, w divisible by 2**depth."""

    def __init__(self, depth: int, channels: int):
        super().__init__()
        self.up1 = Residual(channels, channels)
        self.low1 = Residual(channels, channels)
        self.low2 = Hourglass(depth - 1, channels) if depth > 1 else Residual(channels, channels)
        self.low3 = Residual(channels, channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        low = self.low3(self.low2(self.low1(max_pool2x2(x))))
        return upsample_add(self.up1(x), low)


class StackedHourglass(nn.Module):
    """Stem (stride 4) + ``num_stacks`` hourglasses, each predicting ``num_joints`` heatmaps.

    forward: images (B, 3, H, W) -> (features (B, channels, H/4, W/4) of the last stack,
    list of heatmaps (B, num_joints, H/4, W/4), one per stack). Between stacks the features and
    heatmaps are remapped by 1x1 convs and added to the stack input (intermediate supervision).
    """

    def __init__(self, num_stacks: int = 2, channels: int = 256, depth: int = 4, num_joints: int = 21):
        super().__init__()
        if channels % 4:
            raise ValueError("channels must be divisible by 4")
        self.stem = nn.Sequential(
            nn.Conv2d(3, channels // 4, 7, stride=2, padding=3),
            nn.BatchNorm2d(channels // 4),
            nn.ReLU(inplace=True),
            Residual(channels // 4, channels // 2),
            MaxPool2x2(),
            Residual(channels // 2, channels // 2),
            Residual(channels // 2, channels),
        )
        self.hourglasses = nn.ModuleList(
            nn.Sequential(
                Hourglass(depth, channels),
                Residual(channels, channels),
                nn.Conv2d(channels, channels, 1),
                nn.BatchNorm2d(channels),
                nn.ReLU(inplace=True),
            )
            for _ in range(num_stacks)
        )
        self.heads = nn.ModuleList(nn.Conv2d(channels, num_joints, 1) for _ in range(num_stacks))
        self.remap_features = nn.ModuleList(nn.Conv2d(channels, channels, 1) for _ in range(num_stacks - 1))
        self.remap_heatmaps = nn.ModuleList(nn.Conv2d(num_joints, channels, 1) for _ in range(num_stacks - 1))

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        x = self.stem(images)
        heatmaps = []
        for i, (hourglass, head) in enumerate(zip(self.hourglasses, self.heads)):
            features = hourglass(x)
            heatmaps.append(head(features))
            if i < len(self.remap_features):
                x = x + self.remap_features[i](features) + self.remap_heatmaps[i](heatmaps[-1])
        return features, heatmaps
