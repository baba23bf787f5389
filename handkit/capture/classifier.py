"""The inference side of HandClasNet (paper B, SPEC §5): hand boxes of an RGB-D frame -> gesture
probabilities, with the crop step training uses (:func:`~handkit.data.gesture_crop.gesture_crop`,
:func:`~handkit.data.gesture_crop.depth_input`, :func:`~handkit.data.transforms.to_tensor_image`),
from a training checkpoint (torch) or its ``handkit-export`` ONNX graph (ONNX Runtime).
Units: px, mm."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from handkit.capture.types import Frame
from handkit.checks import check_number
from handkit.data.gesture_crop import depth_input, enlarged_box, gesture_crop
from handkit.data.transforms import to_tensor_image
from handkit.hand.gestures import class_set
from handkit.inference import InferencePath, inference_path
from handkit.onnx_metadata import GESTURE_DEPTH_INPUT, imagenet_input, onnx_session, read_metadata
from handkit.pretrained import check_if_pretrained

#: What handkit's crop step feeds each stream (:meth:`GestureClassifier.inputs`), which an ONNX
#: graph's metadata must agree with.
STREAM_INPUTS = {"rgb": imagenet_input(), "depth": GESTURE_DEPTH_INPUT}


def classifier_settings(data: Mapping[str, Any], num_classes: int, where: str) -> dict[str, Any]:
    """The crop / label settings of a gesture run's ``data`` config (``classes``: a class-set name,
    ``margin_px``, ``gate_mm``) -> ``classes`` (labels in logit order), ``margin_px``, ``gate_mm``;
    ValueError naming ``where`` and the field when one is missing or does not fit the network's
    ``num_classes``."""
    missing = [k for k in ("classes", "margin_px", "gate_mm") if k not in data]
    if missing:
        raise ValueError(f"{where}: no data.{missing[0]} (not a gesture-classification run config)")
    labels = class_set(data["classes"]).labels
    if len(labels) != num_classes:
        raise ValueError(f"{where}: data.classes {data['classes']!r} has {len(labels)} classes but the network has "
                         f"{num_classes}")
    return {"classes": labels,
            "margin_px": float(check_number(f"{where}: data.margin_px", data["margin_px"], 0.0, 1000.0)),
            "gate_mm": float(check_number(f"{where}: data.gate_mm", data["gate_mm"], 0.0, 10000.0, lo_open=True))}


@dataclasses.dataclass
class GestureClassifier:
    """HandClasNet with the crop settings it was trained with.

    network: the torch :class:`~handkit.models.handclasnet.HandClasNet` in eval mode, or an
    ``onnxruntime.InferenceSession`` of its export (inputs named by stream, output ``log_prob``).
    classes: labels in logit order; input_size: crop side S, px; margin_px: box growth per side,
    px; gate_mm: depth gate width, mm; streams: ``rgb`` and / or ``depth``; source: where it was
    loaded from. inference: the torch network's execution path (:mod:`handkit.inference`; unused by
    ONNX Runtime).
    """

    network: Any
    classes: tuple[str, ...]
    input_size: int
    margin_px: float
    gate_mm: float
    streams: tuple[str, ...]
    source: str
    inference: InferencePath = dataclasses.field(default_factory=InferencePath)

    def inputs(self, rgb: np.ndarray, depth: np.ndarray | None, boxes: np.ndarray) -> dict[str, np.ndarray]:
        """The network's inputs for the hands ``boxes`` (N, 4) xyxy px of one frame: ``rgb``
        (N, 3, S, S) ImageNet-normalised, ``depth`` (N, 1, S, S), for the model's streams. ``depth``
        (H, W) mm (0 = invalid) gates the background as in training; None: no gate (every pixel kept),
        refused by a depth stream."""
        if "depth" in self.streams and depth is None:
            raise ValueError(f"classifier {self.source}: the model has a depth stream but the frame has no depth")
        boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        crops = [gesture_crop(rgb, depth, box, self.input_size, self.margin_px, self.gate_mm) for box in boxes]
        size = self.input_size
        make = {"rgb": lambda c: to_tensor_image(c.rgb), "depth": lambda c: depth_input(c, self.gate_mm)}
        return {s: np.stack([make[s](c) for c in crops]) if crops
                else np.zeros((0, len(STREAM_INPUTS[s].channels), size, size), np.float32) for s in self.streams}

    def log_prob(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        """:meth:`inputs` -> (N, C) float32 fused log-probabilities, the N crops in one forward."""
        if hasattr(self.network, "get_inputs"):  # an ONNX Runtime session
            return self.network.run(["log_prob"], inputs)[0]
        import torch

        with torch.no_grad():
            out = self.inference.run(self.network, {s: torch.from_numpy(x) for s, x in inputs.items()})
        return out["log_prob"].numpy()

    def classify(self, rgb: np.ndarray, depth: np.ndarray | None, boxes: np.ndarray) -> np.ndarray:
        """Gesture probabilities of the hands ``boxes`` (N, 4) xyxy px in ``rgb`` (H, W, 3) uint8
        with ``depth`` (H, W) mm or None -> (N, C) float64, rows summing to 1 (product fusion of
        the streams)."""
        inputs = self.inputs(rgb, depth, boxes)
        if not len(next(iter(inputs.values()))):
            return np.zeros((0, len(self.classes)))
        prob = np.exp(self.log_prob(inputs).astype(np.float64))
        return prob / prob.sum(1, keepdims=True)

    def check_frame(self, frame: Frame) -> None:
        """ValueError naming the frame's source when a depth-stream model meets a frame without depth."""
        if "depth" in self.streams and frame.depth is None:
            raise ValueError(f"{frame.name or 'frame'}: the source gives no depth, but backend.classifier "
                             f"{self.source} has a depth stream; use an RGB-D source or an RGB-only classifier "
                             "(experiment=cls_rgb)")

    def label(self, frame: Frame, boxes: np.ndarray) -> list[tuple[str | None, float | None]]:
        """(gesture, its probability) of each hand ``boxes`` (N, 4) xyxy px of a capture frame, from
        its RGB and depth (when the source has one; :meth:`check_frame`). A box that leaves no
        pixel to crop (degenerate, or outside the image) gets (None, None)."""
        self.check_frame(frame)
        h, w = frame.rgb.shape[:2]
        boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        ok = np.array([_croppable(b, self.margin_px, w, h) for b in boxes], bool)
        prob = self.classify(frame.rgb, frame.depth, boxes[ok])
        best = iter((self.classes[k], float(p[k])) for k, p in zip(prob.argmax(1), prob))
        return [next(best) if good else (None, None) for good in ok]


def _croppable(box: np.ndarray, margin_px: float, width: int, height: int) -> bool:
    try:
        enlarged_box(box, margin_px, width, height)
    except ValueError:
        return False
    return True


def load_classifier(path: str | Path, precision: str = "fp32", channels_last: bool = False,
                    what: str = "classifier", expect: Mapping[str, Any] | None = None) -> GestureClassifier:
    """A :class:`GestureClassifier` from a gesture training checkpoint (``.ckpt``: settings from the
    run's ``config.yaml``, torch on the :func:`~handkit.inference.inference_path` of ``precision`` /
    ``channels_last``) or its
    ``handkit-export`` graph (``.onnx``: streams, classes and crop settings from its handkit
    metadata, :func:`~handkit.onnx_metadata.read_metadata`, which ``expect``, settings the caller
    fixes, must agree with; ONNX Runtime; precision and channels_last do not apply). ``what``
    names the setting in errors. ``auto`` is fp32 here: the
    EfficientNets' depthwise convolutions have no fast bf16 kernel, and bf16 measured slower than
    fp32 (reports/perf.md); the fast path for this network is its ONNX graph."""
    check_if_pretrained(path)
    path = Path(path)
    # checks the names now, not at the first frame
    execution = inference_path("fp32" if precision == "auto" else precision, channels_last, what)
    if path.suffix == ".onnx":
        return _load_onnx(path, what, expect)
    from handkit.checkpoints import load_run_network  # a training checkpoint: torch and the network code
    from handkit.models.handclasnet import HandClasNet

    net, run = load_run_network(path, what)
    if not isinstance(net, HandClasNet):
        raise TypeError(f"{what}: {path}: the run's model is {type(net).__name__}, not a HandClasNet gesture classifier")
    settings = classifier_settings(run.get("data") or {}, net.num_classes, f"{what}: {path} (run config.yaml)")
    return GestureClassifier(execution.prepare(net), input_size=int(net.input_size), streams=tuple(net.streams),
                             source=str(path.resolve()), inference=execution, **settings)


def _load_onnx(path: Path, what: str, expect: Mapping[str, Any] | None) -> GestureClassifier:
    session = onnx_session(path, what)
    meta = read_metadata(session, path, "gesture", what, expect)
    streams = tuple(meta.inputs)
    unknown = sorted(set(streams) - set(STREAM_INPUTS))
    if unknown:
        raise meta.error(f"inputs {unknown} are no classifier stream (streams: {sorted(STREAM_INPUTS)})")
    for s in streams:
        meta.check_input(s, STREAM_INPUTS[s])
    classes = meta.names("classes")
    if meta.outputs[0] != "log_prob" or session.get_outputs()[0].shape[-1] != len(classes):
        raise meta.error(f"first output must be log_prob (B, {len(classes)}) for its {len(classes)} classes, got "
                         f"{meta.outputs[0]} of shape {session.get_outputs()[0].shape}")
    return GestureClassifier(session, classes, meta.square_size(), meta.number("margin_px", 0.0, 1000.0), meta.number("gate_mm", 1e-3, 10000.0), streams,
                             str(path.resolve()))
