"""timm backbones of the detectors: DLA-34 pyramid (strides 4-32) and a ResNet C5 (stride 32).

Both take a ``width`` multiplier that scales every stage's channels (1.0 = the published
network, used with ImageNet weights; < 1 = the same architecture, narrower, for the CPU preset).
Weights are never downloaded: ``weights`` is an optional local timm checkpoint file.
"""

from __future__ import annotations

from pathlib import Path

import timm
import torch
from torch import nn

#: Stage channels of timm's ``dla34`` (levels 0-5) and of a ResNet's four stages.
DLA34_CHANNELS: tuple[int, ...] = (16, 32, 64, 128, 256, 512)
RESNET_CHANNELS: tuple[int, ...] = (64, 128, 256, 512)
RESNET_STEM_WIDTH = 64


def scaled_channels(channels: tuple[int, ...], width: float, minimum: int = 4) -> tuple[int, ...]:
    """Stage channels multiplied by ``width``, rounded, at least ``minimum``."""
    if width <= 0:
        raise ValueError(f"backbone width must be > 0, got {width}")
    return tuple(max(minimum, round(c * width)) for c in channels)


def _create(name: str, weights: str | None, **kwargs) -> nn.Module:
    """timm.create_model with features_only, loading ``weights`` (a local file) when given."""
    if weights is not None and not Path(weights).is_file():
        raise FileNotFoundError(f"backbone weights file not found: {weights}")
    overlay = {"file": str(weights)} if weights is not None else None
    return timm.create_model(
        name, pretrained=weights is not None, pretrained_cfg_overlay=overlay, features_only=True, **kwargs
    )


class DLA34Features(nn.Module):
    """timm ``dla34`` levels 2-5: (B, 3, H, W) -> [(B, c_i, H/s, W/s) for s in 4, 8, 16, 32].

    ``channels`` lists the four widths (64, 128, 256, 512 at width 1).
    """

    strides: tuple[int, ...] = (4, 8, 16, 32)

    def __init__(self, width: float = 1.0, weights: str | None = None):
        super().__init__()
        stage_channels = scaled_channels(DLA34_CHANNELS, width)
        self.body = _create("dla34", weights, out_indices=(2, 3, 4, 5), channels=stage_channels)
        self.channels: tuple[int, ...] = tuple(self.body.feature_info.channels())

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        return self.body(images)


class ResNetC5(nn.Module):
    """timm ResNet's last stage C5: (B, 3, H, W) -> (B, c, H/32, W/32).

    ``name`` is a timm ResNet (``resnet18``, ``resnet50``, ...); ``channels`` is C5's width
    (512 for resnet18, 2048 for resnet50 at width 1).
    """

    stride = 32

    def __init__(self, name: str = "resnet50", width: float = 1.0, weights: str | None = None):
        super().__init__()
        if not name.startswith("resnet"):
            raise ValueError(f"ResNetC5 name must be a timm ResNet (resnet18, resnet50, ...), got {name!r}")
        self.body = _create(
            name, weights, out_indices=(4,), channels=scaled_channels(RESNET_CHANNELS, width),
            stem_width=scaled_channels((RESNET_STEM_WIDTH,), width)[0],
        )
        self.channels: int = self.body.feature_info.channels()[-1]

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.body(images)[-1]
