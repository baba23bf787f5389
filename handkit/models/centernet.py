"""CenterNet baseline detector (SPEC §2): DLA-34 -> DLA-up/IDA-up neck (stride 4) -> center,
size and offset heads; max-pool peak decoding."""

from __future__ import annotations

import torch
from torch import nn

from handkit.codecs.centernet import decode_centernet
from handkit.models._registry import register_model
from handkit.models.backbones import DLA34Features
from handkit.models.heads import CENTER_BIAS_INIT, ConvHead
from handkit.models.necks import DLANeck


@register_model("centernet")
class CenterNet(nn.Module):
    """CenterNet on DLA-34 for hands.

    Args:
        num_classes: center heatmap channels (1 "hand", 2 left/right).
        width: DLA-34 channel multiplier (1.0 = the published network).
        head_channels: hidden width of every head (256 for DLA in CenterNet).
        input_size: square training/export input side (512 in the papers); H and W must be
            multiples of 32.
        weights: optional local timm ``dla34`` checkpoint (full width only).

    ``forward(images (B, 3, H, W))`` -> ``center`` (B, C, H/4, W/4) logits, ``size`` (B, 2, ·, ·)
    box w, h in output cells, ``offset`` (B, 2, ·, ·) sub-cell center offset.
    """

    stride = 4

    def __init__(
        self, num_classes: int = 1, width: float = 1.0, head_channels: int = 256, input_size: int = 512,
        weights: str | None = None,
    ):
        super().__init__()
        if num_classes < 1:
            raise ValueError(f"{type(self).__name__}: num_classes must be >= 1, got {num_classes}")
        if input_size % 32:
            raise ValueError(f"{type(self).__name__}: input_size must be a multiple of 32, got {input_size}")
        self.num_classes = num_classes
        self.input_size = input_size
        self.backbone = DLA34Features(width, weights)
        self.neck = DLANeck(self.backbone.channels)
        c = self.neck.out_channels
        self.center_head = ConvHead(c, num_classes, head_channels, CENTER_BIAS_INIT)
        self.size_head = ConvHead(c, 2, head_channels)
        self.offset_head = ConvHead(c, 2, head_channels)

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> stride-4 neck features (B, c, H/4, W/4)."""
        if images.ndim != 4 or images.shape[1] != 3 or images.shape[2] % 32 or images.shape[3] % 32:
            raise ValueError(f"{type(self).__name__}: images must be (B, 3, H, W) with H, W multiples "
                             f"of 32, got {tuple(images.shape)}")
        return self.neck(self.backbone(images))

    def detection_heads(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        """Center / size / offset maps from the neck features."""
        return {
            "center": self.center_head(features),
            "size": self.size_head(features),
            "offset": self.offset_head(features),
        }

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.detection_heads(self.features(images))

    def decode(self, outputs: dict[str, torch.Tensor], k: int = 100) -> dict[str, torch.Tensor]:
        """Top-k detections: :func:`handkit.codecs.centernet.decode_centernet` of the outputs."""
        return decode_centernet(outputs["center"], outputs["size"], outputs["offset"], self.stride, k)
