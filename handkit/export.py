"""Inference graphs as ONNX, one per network family, each carrying its preprocessing as handkit
metadata (:mod:`handkit.onnx_metadata`): a detector with its max-pool peak decoding in the graph
(SPEC §2 decoding), 3DHandPoseNet with its normalised joints and last heatmaps, and the HandClasNet
gesture classifier (two streams or one) with its product fusion (SPEC §5)."""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import onnx
import torch
from torch import nn

from handkit.data.fusion import RGBDFusion
from handkit.models.duhandlocnet import DuHandLocNet
from handkit.models.handclasnet import STREAM_CHANNELS, HandClasNet
from handkit.onnx_metadata import (
    DETECTOR_CLASSES,
    GESTURE_DEPTH_INPUT,
    InputSpec,
    graph_metadata,
    imagenet_input,
)
from handkit.outputs import atomic_output_file

#: Outputs of every exported detector; DuHandLocNet adds :data:`BODY_OUTPUTS`.
DETECTION_OUTPUTS: tuple[str, ...] = ("boxes", "scores", "classes")
BODY_OUTPUTS: tuple[str, ...] = ("sides", "hand_points")
INPUT_NAME = "images"

#: What each output of an exported graph holds (its ``outputs`` metadata).
OUTPUT_MEANING = {
    "boxes": "(B, K, 4) float32 xyxy input px",
    "scores": "(B, K) float32 peak probabilities, best first",
    "classes": "(B, K) int64 index into classes",
    "sides": "(B, K) int64 side from the body: 0 left, 1 right, -1 unknown",
    "hand_points": "(B, 2, 2) float32 input px, the body-FK hand points [left, right]",
    "kp3d_norm": "(B, 21, 3) float32 root-relative joints (handkit.skeleton order) in scale_bone units, "
                 "as seen in the (mirrored) crop",
    "heatmaps": "(B, 21, S/heatmap_stride, S/heatmap_stride) float32 last-stack joint heatmaps; "
                "cell c -> crop px (c + 0.5) heatmap_stride - 0.5",
    "log_prob": "(B, C) float32 fused log-probabilities over classes (product of the streams' softmaxes)",
}

#: The channels of each RGB-D early fusion's image (:mod:`handkit.data.fusion`; D' the inverted depth).
FUSION_CHANNELS = {
    "rgb": ("R", "G", "B"),
    "depth": ("D'", "D'", "D'"),
    "fusion1": ("(R + D') / 2", "(G + D') / 2", "(B + D') / 2"),
    "fusion2": ("D'", "G", "B"),
    "fusion3": ("R of HSV(H, S, D')", "G of HSV(H, S, D')", "B of HSV(H, S, D')"),
}
DEPTH_SCALING = ("D' = 255 - round(255 (clip(depth mm, d_min, d_max) - d_min) / (d_max - d_min)); "
                 "invalid depth (0) -> D' 0 (invalid_depth far) or 255 (near)")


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


def _write_graph(
    model: nn.Module, graph_module: nn.Module, dummy: tuple[torch.Tensor, ...], path: Path, meta: dict[str, str],
    input_names: Sequence[str], output_names: Sequence[str], opset: int, inputs: Iterable[str | Path], force: bool,
) -> Path:
    """Trace ``graph_module`` (wrapping ``model``, in eval mode) on ``dummy`` into ONNX at ``path``:
    batch axis dynamic, metadata ``meta`` (:func:`handkit.onnx_metadata.graph_metadata`), written
    to a temporary file beside ``path``, checked with ``onnx.checker`` and renamed into place
    (:func:`handkit.outputs.atomic_output_file`). ``model``'s train / eval mode is restored."""
    was_training = model.training
    graph_module.eval()  # the exporter restores this mode on every submodule
    try:
        with atomic_output_file(path, "handkit-export", inputs=inputs, force=force) as tmp, torch.no_grad(), \
                warnings.catch_warnings():
            # the shape checks (and a detector's min(k, cells)) are Python values: fixed for the static H, W
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            # the TorchScript-based exporter is chosen on purpose (fast, matches PyTorch to 1e-5)
            warnings.filterwarnings("ignore", "You are using the legacy TorchScript-based ONNX export")
            torch.onnx.export(
                graph_module, dummy, str(tmp), input_names=list(input_names), output_names=list(output_names),
                dynamic_axes={name: {0: "batch"} for name in (*input_names, *output_names)},
                opset_version=opset, dynamo=False,
            )
            graph = onnx.load(tmp)
            for key, value in meta.items():
                graph.metadata_props.add(key=key, value=value)
            onnx.save(graph, tmp)
            onnx.checker.check_model(tmp, full_check=True)
    finally:
        model.train(was_training)
    return path


def export_onnx(
    model: nn.Module, path: str | Path, input_size: int | tuple[int, int], k: int = 100, opset: int = 17,
    inputs: Iterable[str | Path] = (), force: bool = False, fusion: RGBDFusion | None = None,
) -> Path:
    """Write ``model`` (a detector) with its decoding as an ONNX graph at ``path``.

    input_size: H = W or (H, W) of the exported input, multiples of 32; the batch axis is dynamic.
    The graph is traced in eval mode (HandDetNet's corner head is absent) by the TorchScript-based
    exporter (``dynamo=False``: under a second; the torch.export-based one takes ~5 s), written to
    a temporary file beside ``path``, checked with ``onnx.checker`` and renamed into place.
    Metadata (:mod:`handkit.onnx_metadata`, task ``detection``): the input size, its channels
    (:data:`FUSION_CHANNELS`) and ImageNet normalisation, the outputs, ``classes``
    (:data:`~handkit.onnx_metadata.DETECTOR_CLASSES`), ``k``, ``stride`` and the RGB-D early
    ``fusion`` the detector was trained with (``fusion`` / ``d_min`` / ``d_max`` / ``invalid_depth``, the run's ``data.*``;
    default rgb), which :func:`handkit.capture.estimators.load_detector` applies to each frame.
    ``path`` follows :mod:`handkit.outputs`: it may overwrite only a file a handkit tool wrote
    (``force``: any file) and is never one of ``inputs`` (the checkpoint) or inside them.
    Returns ``path``. A HandClasNet goes to :func:`export_classifier_onnx`.
    """
    if isinstance(model, HandClasNet):
        raise TypeError("export_onnx: HandClasNet is a gesture classifier, not a detector; use export_classifier_onnx")
    height, width = (input_size, input_size) if isinstance(input_size, int) else tuple(input_size)
    if height < 32 or width < 32 or height % 32 or width % 32:
        raise ValueError(f"export_onnx: input_size must be multiples of 32 (>= 32), got {input_size}")
    if model.num_classes not in DETECTOR_CLASSES:
        raise ValueError(f"export_onnx: a detector has 1 (hand) or 2 (left, right) classes, got {model.num_classes}")
    fusion = fusion or RGBDFusion()
    wrapper = DetectorWithDecoding(model, k)
    dummy = torch.zeros(1, 3, height, width, device=next(model.parameters()).device)
    image = imagenet_input(FUSION_CHANNELS[fusion.mode], "uint8 / 255" + (f"; {DEPTH_SCALING}" if fusion.needs_depth
                                                                           else ""))
    meta = graph_metadata(
        "detection", type(model).__name__, (height, width), {INPUT_NAME: image},
        {name: OUTPUT_MEANING[name] for name in wrapper.output_names},
        {"classes": DETECTOR_CLASSES[model.num_classes], "k": k, "stride": int(model.stride)} | fusion.settings())
    return _write_graph(model, wrapper, (dummy,), Path(path), meta, [INPUT_NAME], wrapper.output_names, opset,
                        inputs, force)


class PoseOutputs(nn.Module):
    """3DHandPoseNet with a flat output tuple, for export: ``forward(images (B, 3, S, S))`` ->
    ``kp3d_norm`` (B, 21, 3) root-relative joints in reference-bone units, ``heatmaps`` (B, 21, S/4,
    S/4) of the last hourglass stack (what the crop step's wrist pixel is decoded from)."""

    output_names = ("kp3d_norm", "heatmaps")

    def __init__(self, pose: nn.Module):
        super().__init__()
        self.pose = pose

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.pose(images)
        return out["kp3d_norm"].float(), out["heatmaps"][-1].float()


#: The crop settings a pose graph's metadata carries (the run's ``data.*``), read back by
#: :func:`handkit.capture.estimators.load_estimator`.
POSE_CROP_SETTINGS = ("crop_enlarge", "scale_bone", "canonical_side")
POSE_SCALING = ("uint8 / 255 of the hand crop: the box's square grown by crop_enlarge (handkit.data.transforms."
                "crop_hand), a hand of the other side mirrored into canonical_side")


def export_pose_onnx(model: nn.Module, path: str | Path, input_size: int, opset: int = 17,
                     inputs: Iterable[str | Path] = (), force: bool = False,
                     crop: Mapping | None = None) -> Path:
    """Write a 3DHandPoseNet as an ONNX graph at ``path``: input ``images`` (B, 3, S, S)
    ImageNet-normalised crops (S = ``input_size``, a multiple of 8 x the model's ``fc_grid``: the
    regressors' maps are S / 8 wide, so the FC pooling is a plain average pool), outputs
    :class:`PoseOutputs`'. Metadata (:mod:`handkit.onnx_metadata`, task ``pose3d``): the input,
    the outputs, ``heatmap_stride`` and ``crop``, the run's :data:`POSE_CROP_SETTINGS`
    (``data.*``), so that the capture chain crops as training did (``canonical_side`` "none" for
    null); without ``crop`` (a timing export) the graph lacks them and the capture chain refuses
    it. Written, checked and guarded as :func:`export_onnx`. Returns ``path``."""
    quantum = 8 * int(getattr(model, "fc_grid", 1))
    if input_size % quantum:
        raise ValueError(f"export_pose_onnx: input_size must be a multiple of {quantum} (8 x fc_grid), got {input_size}")
    if crop is not None:
        missing = [k for k in POSE_CROP_SETTINGS if k not in crop]
        if missing:
            raise ValueError(f"export_pose_onnx: crop settings lack {missing} (the run's data.* keys)")
    wrapper = PoseOutputs(model)
    dummy = (torch.zeros(1, 3, input_size, input_size, device=next(model.parameters()).device),)
    meta = graph_metadata(
        "pose3d", type(model).__name__, (input_size, input_size), {INPUT_NAME: imagenet_input(scaling=POSE_SCALING)},
        {name: OUTPUT_MEANING[name] for name in wrapper.output_names},
        {"heatmap_stride": int(model.heatmap_stride)} | {k: crop[k] for k in POSE_CROP_SETTINGS if crop is not None})
    return _write_graph(model, wrapper, dummy, Path(path), meta, [INPUT_NAME], wrapper.output_names, opset,
                        inputs, force)


#: What each stream's input of a classifier graph holds (its ``inputs`` metadata).
CLASSIFIER_INPUTS: dict[str, InputSpec] = {
    "rgb": imagenet_input(scaling="uint8 / 255 of the hand crop (the box grown by margin_px, resized to S x S), "
                                  "pixels outside the depth gate 0 before normalising"),
    "depth": GESTURE_DEPTH_INPUT,
}


class ClassifierOutputs(nn.Module):
    """HandClasNet with one positional input per stream and a flat output tuple, for export.

    ``forward(*x)``, one (B, C_s, S, S) per stream of ``classifier.streams`` in order ->
    ``log_prob`` (B, C) fused log-probabilities, then ``logits_<stream>`` (B, C) per stream
    (:attr:`output_names`).
    """

    def __init__(self, classifier: HandClasNet):
        super().__init__()
        self.classifier = classifier
        self.output_names = ("log_prob", *(f"logits_{s}" for s in classifier.streams))

    def forward(self, *x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.classifier(dict(zip(self.classifier.streams, x)))
        return (out["log_prob"], *(out["logits"][s].float() for s in self.classifier.streams))


def export_classifier_onnx(
    model: HandClasNet, path: str | Path, classes: Sequence[str], margin_px: float, gate_mm: float,
    input_size: int | None = None, opset: int = 17, inputs: Iterable[str | Path] = (), force: bool = False,
) -> Path:
    """Write the gesture classifier ``model`` (two streams or one) as an ONNX graph at ``path``.

    Inputs: one per stream (``rgb`` (B, 3, S, S), ``depth`` (B, 1, S, S)), dynamic batch; outputs
    :class:`ClassifierOutputs`'. Metadata (:mod:`handkit.onnx_metadata`, task ``gesture``): each
    stream's input (:data:`CLASSIFIER_INPUTS`), the outputs, and the run's crop settings
    (``data.*``): ``classes`` (labels in logit order), ``margin_px``, ``gate_mm``, so that
    :func:`handkit.capture.classifier.load_classifier` crops as training did. ``input_size`` must
    be None or the model's own. Written, checked and guarded as :func:`export_onnx`. Returns ``path``.
    """
    size = int(model.input_size)
    if input_size is not None and input_size != size:
        raise ValueError(
            f"export_classifier_onnx: input_size {input_size} differs from the classifier's input_size {size}: a "
            "gesture classifier is exported at the crop side it was trained on (data.input_size), which its "
            "metadata tells inference to crop at; omit --input-size"
        )
    if len(classes) != model.num_classes:
        raise ValueError(f"export_classifier_onnx: {len(classes)} classes given for a model with {model.num_classes}")
    wrapper = ClassifierOutputs(model)
    device = next(model.parameters()).device
    dummy = tuple(torch.zeros(1, STREAM_CHANNELS[s], size, size, device=device) for s in model.streams)
    meaning = {"log_prob": OUTPUT_MEANING["log_prob"]} | {
        f"logits_{s}": f"(B, C) float32 the {s} stream's logits over classes" for s in model.streams}
    meta = graph_metadata("gesture", type(model).__name__, (size, size), {s: CLASSIFIER_INPUTS[s] for s in model.streams},
                          meaning, {"classes": tuple(classes), "margin_px": float(margin_px), "gate_mm": float(gate_mm)})
    return _write_graph(model, wrapper, dummy, Path(path), meta, model.streams, wrapper.output_names, opset,
                        inputs, force)
