"""HandClasNet (paper B, SPEC §5): static hand-gesture classification from an RGB crop and a depth
crop, two EfficientNet streams whose class probabilities are multiplied.

``P(C | x) ∝ P_rgb(C | x_rgb) · P_depth(C | x_depth)``, renormalised over the classes; computed in
log space (``log_softmax`` summed, then ``log_softmax`` again), so a product of small
probabilities never underflows. With one stream (``streams=("rgb",)`` or ``("depth",)``) the
same file is the single-stream baseline of Table VI.
"""

from __future__ import annotations

import timm
import torch
import torch.nn.functional as F
from torch import nn

from handkit.models._registry import register_model

#: Input channels of each stream: RGB crop (ImageNet-normalised), depth crop (1 channel, gated and scaled).
STREAM_CHANNELS = {"rgb": 3, "depth": 1}


def product_fusion(logits: dict[str, torch.Tensor]) -> torch.Tensor:
    """Log of the renormalised product of the streams' softmax probabilities: ``{stream: (B, C)
    logits}`` -> (B, C) log-probabilities, ``log_softmax(Σ_s log_softmax(z_s))``."""
    return F.log_softmax(sum(F.log_softmax(z.float(), dim=-1) for z in logits.values()), dim=-1)


@register_model("handclasnet")
class HandClasNet(nn.Module):
    """Two-stream (or one-stream) EfficientNet gesture classifier.

    Args:
        num_classes: gestures in the class set.
        streams: ``("rgb", "depth")`` for HandClasNet, one of them for a single-stream model.
        backbone: timm EfficientNet name (``efficientnet_b5`` in the paper; a small one such as
            ``efficientnet_b0`` for the CPU preset). Each stream is its own network (no weight sharing).
        input_size: square crop side (112 in the paper).
        drop_rate: dropout before each classifier.
        weights: optional local timm checkpoint per stream name (``{"rgb": path}``); nothing is downloaded.

    ``forward({"rgb": (B, 3, S, S), "depth": (B, 1, S, S)})`` -> ``logits`` {stream: (B, C)} and
    ``log_prob`` (B, C): the fused log-probabilities (a single stream's ``log_softmax``).
    """

    def __init__(self, num_classes: int, streams: tuple[str, ...] | list[str] = ("rgb", "depth"),
                 backbone: str = "efficientnet_b5", input_size: int = 112, drop_rate: float = 0.2,
                 weights: dict[str, str] | None = None):
        super().__init__()
        streams = tuple(streams)
        if not streams or len(set(streams)) != len(streams) or not set(streams) <= set(STREAM_CHANNELS):
            raise ValueError(f"HandClasNet: streams must be distinct names of {tuple(STREAM_CHANNELS)}, got {streams}")
        if num_classes < 2:
            raise ValueError(f"HandClasNet: num_classes must be >= 2, got {num_classes}")
        if input_size < 32:
            raise ValueError(f"HandClasNet: input_size must be >= 32 (the backbone's stride), got {input_size}")
        self.streams, self.num_classes, self.input_size = streams, num_classes, input_size
        weights = weights or {}
        unknown = set(weights) - set(streams)
        if unknown:
            raise ValueError(f"HandClasNet: weights for streams {sorted(unknown)} that the model does not have")
        self.nets = nn.ModuleDict({
            s: timm.create_model(backbone, pretrained=False, num_classes=num_classes, in_chans=STREAM_CHANNELS[s],
                                 drop_rate=drop_rate)
            for s in streams
        })
        for s, path in weights.items():
            state = torch.load(path, map_location="cpu", weights_only=True)
            state = {k: v for k, v in state.items() if not k.startswith("classifier.")}  # a new class set
            missing, _ = self.nets[s].load_state_dict(state, strict=False)
            if [k for k in missing if not k.startswith("classifier.")]:
                raise ValueError(f"HandClasNet: {path} lacks backbone weights {missing[:3]} for stream {s!r}")

    def forward(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | dict[str, torch.Tensor]]:
        for s in self.streams:
            x = inputs.get(s)
            if x is None or x.ndim != 4 or x.shape[1] != STREAM_CHANNELS[s]:
                raise ValueError(f"HandClasNet: input {s!r} must be (B, {STREAM_CHANNELS[s]}, H, W), got "
                                 f"{None if x is None else tuple(x.shape)}")
        logits = {s: self.nets[s](inputs[s]) for s in self.streams}
        return {"logits": logits, "log_prob": product_fusion(logits)}
