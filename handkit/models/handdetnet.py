"""HandDetNet (paper B, SPEC §2): CenterNet plus a 4-corner heatmap head used in training only."""

from __future__ import annotations

import torch

from handkit.models._registry import register_model
from handkit.models.centernet import CenterNet
from handkit.models.heads import CENTER_BIAS_INIT, ConvHead


@register_model("handdetnet")
class HandDetNet(CenterNet):
    """CenterNet + corner head (top-left, top-right, bottom-left, bottom-right heatmaps).

    Same arguments and outputs as :class:`CenterNet`; in training mode the output also has
    ``corners`` (B, 4, H/4, W/4) logits. In eval mode the corner head is not run, so it is
    absent from traced / exported graphs.
    """

    def __init__(
        self, num_classes: int = 1, width: float = 1.0, head_channels: int = 256, input_size: int = 512,
        weights: str | None = None,
    ):
        super().__init__(num_classes, width, head_channels, input_size, weights)
        self.corner_head = ConvHead(self.neck.out_channels, 4, head_channels, CENTER_BIAS_INIT)

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        features = self.features(images)
        out = self.detection_heads(features)
        if self.training:
            out["corners"] = self.corner_head(features)
        return out
