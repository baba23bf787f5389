"""DuHandLocNet (paper A, SPEC §2): the CenterNet hand detector in parallel with a SimpleBaseline
body-pose subnetwork whose forward-kinematics hand points constrain and label the hands."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from handkit.codecs.heatmap import decode_heatmaps
from handkit.models._registry import register_model
from handkit.models.backbones import ResNetC5
from handkit.models.body_fk import assign_handedness, fk_hand_points
from handkit.models.centernet import CenterNet
from handkit.models.heads import DeconvHeatmapHead
from handkit.skeleton import NUM_BODY_KEYPOINTS


class SimpleBaselineBody(nn.Module):
    """SimpleBaseline body pose: ResNet C5 + 3 deconvs -> (B, k, H/4, W/4) body heatmaps."""

    def __init__(self, backbone: str = "resnet50", width: float = 1.0, channels: int = 256,
                 num_keypoints: int = NUM_BODY_KEYPOINTS, weights: str | None = None):
        super().__init__()
        self.backbone = ResNetC5(backbone, width, weights)
        self.head = DeconvHeatmapHead(self.backbone.channels, num_keypoints, channels)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.head(self.backbone(images))


@register_model("duhandlocnet")
class DuHandLocNet(CenterNet):
    """Dual-hand localisation: :class:`CenterNet` ∥ :class:`SimpleBaselineBody`.

    Args (besides CenterNet's):
        body_backbone: timm ResNet of the body net (``resnet50``); body_width: its channel
            multiplier; body_channels: deconv filters (256); body_weights: optional local checkpoint.
        fk_ratio: r of the FK hand point ``P_wrist + r (P_wrist - P_elbow)``.
        gate_px: handedness gate, input px: a hand takes the nearest FK point's side when closer.
        body_beta: soft-argmax sharpness on the body heatmaps (peak ~1).
        body_input_size: side of the image the body net sees (None: ``input_size``); a divisor
            f = input_size / body_input_size of it, the image average-pooled by f (a box-filter
            downscale). The body sets only the sides and L_b, and SPEC leaves its size open:
            256 at 512 halves the network's FLOPs (AP effect: reports/perf.md).

    ``forward`` adds ``body`` (B, 10, H/(4f), W/(4f)) heatmaps to CenterNet's outputs;
    :attr:`body_stride` = 4 f input px per body heatmap px.
    """

    def __init__(
        self, num_classes: int = 1, width: float = 1.0, head_channels: int = 256, input_size: int = 512,
        weights: str | None = None, body_backbone: str = "resnet50", body_width: float = 1.0,
        body_channels: int = 256, body_weights: str | None = None, *, fk_ratio: float, gate_px: float,
        body_beta: float, body_input_size: int | None = None,
    ):
        super().__init__(num_classes, width, head_channels, input_size, weights)
        body_input_size = input_size if body_input_size is None else int(body_input_size)
        if body_input_size < 32 or body_input_size % 32 or input_size % body_input_size:
            raise ValueError(f"DuHandLocNet: body_input_size must be a multiple of 32 dividing input_size={input_size}, "
                             f"got {body_input_size}")
        self.body_input_size = body_input_size
        self.body_factor = input_size // body_input_size
        self.body_stride = self.stride * self.body_factor
        self.body_net = SimpleBaselineBody(body_backbone, body_width, body_channels, NUM_BODY_KEYPOINTS, body_weights)
        self.fk_ratio = fk_ratio
        self.gate_px = gate_px
        self.body_beta = body_beta

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        out = self.detection_heads(self.features(images))
        body_images = images if self.body_factor == 1 else F.avg_pool2d(images, self.body_factor)
        out["body"] = self.body_net(body_images)
        return out

    def decode(self, outputs: dict[str, torch.Tensor], k: int = 100) -> dict[str, torch.Tensor]:
        """CenterNet detections plus ``body_points`` (B, 10, 2) px, ``hand_points`` (B, 2, 2) px
        FK [left, right], and ``sides`` (B, K) long (0 left, 1 right, -1 unknown): the nearest FK
        point within ``gate_px``, else the class (2 classes) or unknown (1 class)."""
        dets = super().decode(outputs, k)
        body_points = decode_heatmaps(outputs["body"], self.body_stride, self.body_beta)
        hand_points = fk_hand_points(body_points, self.fk_ratio)
        class_sides = dets["classes"] if self.num_classes == 2 else torch.full_like(dets["classes"], -1)
        sides = assign_handedness(dets["centers"], class_sides, hand_points, self.gate_px)
        return {**dets, "body_points": body_points, "hand_points": hand_points, "sides": sides}
