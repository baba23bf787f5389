"""Inference graphs as ONNX: a detector with its max-pool peak decoding in one module (SPEC §2
decoding, done inside the graph), and the HandClasNet gesture classifier with its product fusion
(SPEC §5)."""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path

import onnx
import torch
from torch import nn

from handkit.data.fusion import RGBDFusion
from handkit.models.duhandlocnet import DuHandLocNet
from handkit.models.handclasnet import STREAM_CHANNELS, HandClasNet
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


def _write_graph(
    model: nn.Module, graph_module: nn.Module, dummy: tuple[torch.Tensor, ...], path: Path, input_names: Sequence[str],
    output_names: Sequence[str], meta: dict[str, str], opset: int, inputs: Iterable[str | Path], force: bool,
) -> Path:
    """Trace ``graph_module`` (wrapping ``model``, in eval mode) on ``dummy`` into ONNX at ``path``:
    batch axis dynamic, metadata ``meta``, written to a temporary file beside ``path``, checked
    with ``onnx.checker`` and renamed into place (:func:`handkit.outputs.atomic_output_file`).
    ``model``'s train / eval mode is restored."""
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
    Metadata records the input size, k, the output names, the number of classes, the expected
    normalisation and the RGB-D early ``fusion`` the detector was trained with (``fusion`` /
    ``d_min`` / ``d_max`` / ``invalid_depth``, the run's ``data.*``; default rgb), which
    :func:`handkit.capture.estimators.load_detector` applies to each frame.
    ``path`` follows :mod:`handkit.outputs`: it may overwrite only a file a handkit tool wrote
    (``force``: any file) and is never one of ``inputs`` (the checkpoint) or inside them.
    Returns ``path``. A HandClasNet goes to :func:`export_classifier_onnx`.
    """
    if isinstance(model, HandClasNet):
        raise TypeError("export_onnx: HandClasNet is a gesture classifier, not a detector; use export_classifier_onnx")
    height, width = (input_size, input_size) if isinstance(input_size, int) else tuple(input_size)
    if height < 32 or width < 32 or height % 32 or width % 32:
        raise ValueError(f"export_onnx: input_size must be multiples of 32 (>= 32), got {input_size}")
    wrapper = DetectorWithDecoding(model, k)
    dummy = torch.zeros(1, 3, height, width, device=next(model.parameters()).device)
    meta = {"input_size": f"{height}x{width}", "k": str(k), "outputs": ",".join(wrapper.output_names),
            "detector": type(model).__name__, "num_classes": str(model.num_classes),
            "normalisation": "ImageNet mean/std on RGB in [0, 1]"} | (fusion or RGBDFusion()).settings()
    return _write_graph(model, wrapper, (dummy,), Path(path), [INPUT_NAME], wrapper.output_names, meta, opset,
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


def export_pose_onnx(model: nn.Module, path: str | Path, input_size: int, opset: int = 17,
                     inputs: Iterable[str | Path] = (), force: bool = False,
                     crop: dict | None = None) -> Path:
    """Write a 3DHandPoseNet as an ONNX graph at ``path``: input ``images`` (B, 3, S, S)
    ImageNet-normalised crops (S = ``input_size``, a multiple of 8 x the model's ``fc_grid``: the
    regressors' maps are S / 8 wide, so the FC pooling is a plain average pool), outputs
    :class:`PoseOutputs`'. ``crop``: the run's :data:`POSE_CROP_SETTINGS` (``data.*``), written as
    metadata beside ``input_size``, ``heatmap_stride`` and ``normalisation`` so that the capture
    chain crops as training did (``canonical_side`` "none" for null). Written, checked and guarded
    as :func:`export_onnx`. Returns ``path``."""
    quantum = 8 * int(getattr(model, "fc_grid", 1))
    if input_size % quantum:
        raise ValueError(f"export_pose_onnx: input_size must be a multiple of {quantum} (8 x fc_grid), got {input_size}")
    wrapper = PoseOutputs(model)
    dummy = (torch.zeros(1, 3, input_size, input_size, device=next(model.parameters()).device),)
    meta = {"input_size": f"{input_size}x{input_size}", "outputs": ",".join(wrapper.output_names),
            "model": type(model).__name__, "normalisation": "ImageNet mean/std on RGB in [0, 1]",
            "heatmap_stride": str(int(getattr(model, "heatmap_stride", 4)))}
    if crop is not None:
        missing = [k for k in POSE_CROP_SETTINGS if k not in crop]
        if missing:
            raise ValueError(f"export_pose_onnx: crop settings lack {missing} (the run's data.* keys)")
        meta |= {k: "none" if crop[k] is None else str(crop[k]) for k in POSE_CROP_SETTINGS}
    return _write_graph(model, wrapper, dummy, Path(path), [INPUT_NAME], wrapper.output_names, meta, opset,
                        inputs, force)


#: What a classifier graph's inputs hold (its ``normalisation`` metadata).
CLASSIFIER_NORMALISATION = json.dumps({
    "rgb": "ImageNet mean/std on RGB in [0, 1]; pixels outside the depth gate 0 before normalising",
    "depth": "(d - median hand depth) / (gate_mm / 2) on the hand, 0 elsewhere",
})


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
    """Write the gesture classifier ``model`` as an ONNX graph at ``path``.

    Inputs: one per stream (``rgb`` (B, 3, S, S), ``depth`` (B, 1, S, S)), dynamic batch; outputs
    :class:`ClassifierOutputs`'. ``classes`` (labels in logit order), ``margin_px``, ``gate_mm``:
    the run's crop settings (``data.*``), written as metadata beside ``input_size`` ("SxS"),
    ``streams`` (comma-separated) and ``normalisation`` (JSON), so that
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
    meta = {"classes": json.dumps(list(classes)), "input_size": f"{size}x{size}", "margin_px": repr(float(margin_px)),
            "gate_mm": repr(float(gate_mm)), "streams": ",".join(model.streams),
            "outputs": ",".join(wrapper.output_names), "classifier": type(model).__name__,
            "normalisation": CLASSIFIER_NORMALISATION}
    return _write_graph(model, wrapper, dummy, Path(path), model.streams, wrapper.output_names, meta, opset,
                        inputs, force)
