"""Prediction heads: CenterNet-style conv heads and the SimpleBaseline deconvolution head."""

from __future__ import annotations

import torch
from torch import nn

#: CenterNet's center-heatmap bias: sigmoid(-2.19) ~= 0.1 foreground prior at initialisation.
CENTER_BIAS_INIT = -2.19


class ConvHead(nn.Sequential):
    """conv3x3 - ReLU - conv1x1: (B, in_channels, h, w) -> (B, out_channels, h, w).

    The last conv's bias starts at ``bias_init`` (CENTER_BIAS_INIT for heatmap heads, 0 else).
    """

    def __init__(self, in_channels: int, out_channels: int, head_channels: int, bias_init: float = 0.0):
        super().__init__(
            nn.Conv2d(in_channels, head_channels, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(head_channels, out_channels, 1),
        )
        nn.init.constant_(self[-1].bias, bias_init)


class DeconvHeatmapHead(nn.Module):
    """SimpleBaseline head: 3 x (ConvTranspose 4x4 stride 2, BN, ReLU) then conv1x1 to heatmaps.

    (B, in_channels, h, w) -> (B, num_heatmaps, 8h, 8w); ``channels`` deconv filters (256 in the
    paper). Weights initialised N(0, 0.001) as SimpleBaseline.
    """

    def __init__(self, in_channels: int, num_heatmaps: int, channels: int = 256):
        super().__init__()
        layers: list[nn.Module] = []
        for i in range(3):
            layers += [
                nn.ConvTranspose2d(in_channels if i == 0 else channels, channels, 4, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(channels),
                nn.ReLU(inplace=True),
            ]
        self.deconv = nn.Sequential(*layers)
        self.final = nn.Conv2d(channels, num_heatmaps, 1)
        for m in self.modules():
            if isinstance(m, (nn.ConvTranspose2d, nn.Conv2d)):
                nn.init.normal_(m.weight, std=0.001)
        nn.init.zeros_(self.final.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.final(self.deconv(x))
