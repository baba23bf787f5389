"""Detector inference graphs: a detector with its max-pool peak decoding in one module, and its
ONNX export (SPEC §2 decoding, done inside the graph)."""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from pathlib import Path

import onnx
import torch
from torch import nn

from handkit.models.duhandlocnet import DuHandLocNet
from handkit.outputs import atomic_output_file

#: Outputs of every exported detector; DuHandLocNet adds :data:`BODY_OUTPUTS`.
DETECTION_OUTPUTS: tuple[str, ...] = ("boxes", "scores", "classes")
BODY_OUTPUTS: tuple[str, ...] = ("sides", "hand_points")
INPUT_NAME = "images"


class DetectorWithDecoding(nn.Module):
    """A CenterNet-family detector followed by its decoding (3x3 max-pool peaks, top-k).

    ``forward(images (B, 3, H, W) ImageNet-normalised)`` -> tuple in :attr:`output_names` order:
    ``boxes`` (B, K, 4) xyxy input px, ``scores`` (B, K) probabilities, ``classes`` (B, K) int64;
    for DuHandLocNet also ``sides`` (B, K) int64 (0 left, 1 right, -1 unknown) and ``hand_points``
    (B, 2, 2) input px FK hand points [left, right]. K = min(k, classes x H/4 x W/4). Decoding
    runs in fp32 whatever the network's dtype.
    """

    def __init__(self, detector: nn.Module, k: int = 100):
        super().__init__()
        if k < 1:
            raise ValueError(f"DetectorWithDecoding: k must be >= 1, got {k}")
        self.detector = detector
        self.k = k
        self.output_names = DETECTION_OUTPUTS + (BODY_OUTPUTS if isinstance(detector, DuHandLocNet) else ())

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
        maps = {name: m.float() for name, m in self.detector(images).items()}  # bf16 autocast -> fp32 boxes
        dets = self.detector.decode(maps, self.k)
        return tuple(dets[name] for name in self.output_names)


def export_onnx(
    model: nn.Module, path: str | Path, input_size: int | tuple[int, int], k: int = 100, opset: int = 17,
    inputs: Iterable[str | Path] = (), force: bool = False,
) -> Path:
    """Write ``model`` (a detector) with its decoding as an ONNX graph at ``path``.

    input_size: H = W or (H, W) of the exported input, multiples of 32; the batch axis is dynamic.
    The graph is traced in eval mode (HandDetNet's corner head is absent) by the TorchScript-based
    exporter (``dynamo=False``: under a second; the torch.export-based one takes ~5 s), written to
    a temporary file beside ``path``, checked with ``onnx.checker`` and renamed into place.
    Metadata records the input size, k, the output names, the number of classes and the expected
    normalisation.
    ``path`` follows :mod:`handkit.outputs`: it may overwrite only a file a handkit tool wrote
    (``force``: any file) and is never one of ``inputs`` (the checkpoint) or inside them.
    Returns ``path``.
    """
    height, width = (input_size, input_size) if isinstance(input_size, int) else tuple(input_size)
    if height < 32 or width < 32 or height % 32 or width % 32:
        raise ValueError(f"export_onnx: input_size must be multiples of 32 (>= 32), got {input_size}")
    path = Path(path)
    was_training = model.training
    wrapper = DetectorWithDecoding(model, k).eval()  # the exporter restores this mode on every submodule
    dummy = torch.zeros(1, 3, height, width, device=next(model.parameters()).device)
    try:
        with atomic_output_file(path, "handkit-export", inputs=inputs, force=force) as tmp, torch.no_grad(), \
                warnings.catch_warnings():
            # the shape checks and min(k, cells) are Python values: fixed for the static H, W
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            # the TorchScript-based exporter is chosen on purpose (fast, matches PyTorch to 1e-5)
            warnings.filterwarnings("ignore", "You are using the legacy TorchScript-based ONNX export")
            torch.onnx.export(
                wrapper, (dummy,), str(tmp), input_names=[INPUT_NAME], output_names=list(wrapper.output_names),
                dynamic_axes={name: {0: "batch"} for name in (INPUT_NAME, *wrapper.output_names)},
                opset_version=opset, dynamo=False,
            )
            graph = onnx.load(tmp)
            meta = {"input_size": f"{height}x{width}", "k": str(k), "outputs": ",".join(wrapper.output_names),
                    "detector": type(model).__name__, "num_classes": str(model.num_classes), "normalisation": "ImageNet mean/std on RGB in [0, 1]"}
            for key, value in meta.items():
                graph.metadata_props.add(key=key, value=value)
            onnx.save(graph, tmp)
            onnx.checker.check_model(tmp, full_check=True)
    finally:
        model.train(was_training)
    return path
