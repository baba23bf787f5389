"""The handkit metadata of an exported ONNX graph (its ``metadata_props``): the preprocessing a
runtime applies to feed the graph as training did, and what its outputs mean. Written by
:mod:`handkit.export` (:func:`graph_metadata`), read back by the capture chain's loaders
(:func:`read_metadata`), versioned so that a reader refuses what it cannot read.

Keys of every graph (values are strings; lists and tables are JSON):

- ``handkit_onnx_version``: :data:`VERSION`.
- ``task``: ``detection`` | ``pose3d`` | ``gesture``; ``network``: the model class
  (``CenterNet``, ``HandDetNet``, ``DuHandLocNet``, ``Pose3DNet``, ``HandClasNet``).
- ``input_layout``: ``NCHW`` (batch axis dynamic); ``input_size``: ``HxW`` px of every input.
- ``inputs``: ``{input name: {"channels": [...], "scaling": ..., "mean": [...], "std": [...]}}``:
  the channels in order, how their values are made from the frame, and the per-channel
  normalisation ``(value - mean) / std`` the graph expects (:class:`InputSpec`).
- ``outputs``: ``{output name: shape and units}``, in graph order.

and the keys of its task (:data:`TASK_KEYS`): detection ``classes`` (JSON names in class-index
order), ``k``, ``stride``, the RGB-D fusion ``fusion`` / ``d_min`` / ``d_max`` (mm) /
``invalid_depth``; pose3d ``heatmap_stride``, ``crop_enlarge``, ``scale_bone``,
``canonical_side`` (``none`` for null); gesture ``classes``, ``margin_px``, ``gate_mm`` (mm),
its streams being its inputs (``rgb``, ``depth``).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from handkit.data.transforms import IMAGENET_MEAN, IMAGENET_STD

#: The metadata format version written; a reader refuses any other.
VERSION = "1"
VERSION_KEY = "handkit_onnx_version"
LAYOUT = "NCHW"
COMMON_KEYS = (VERSION_KEY, "task", "network", "input_layout", "input_size", "inputs", "outputs")
TASK_KEYS = {
    "detection": ("classes", "k", "stride", "fusion", "d_min", "d_max", "invalid_depth"),
    "pose3d": ("heatmap_stride", "crop_enlarge", "scale_bone", "canonical_side"),
    "gesture": ("classes", "margin_px", "gate_mm"),
}
#: The class names of a detector by its number of classes: one side-agnostic class, or the two
#: sides (``data.classes`` hand | sides); a two-class detector's class index is its side.
DETECTOR_CLASSES = {1: ("hand",), 2: ("left", "right")}
REEXPORT = "re-export it with handkit-export ckpt_path=<the run's checkpoint>"


@dataclasses.dataclass(frozen=True)
class InputSpec:
    """One input of a graph: ``channels`` (names, in order), ``scaling`` (how the values are made
    from the frame, before normalisation), ``mean`` / ``std`` (per channel: the graph sees
    ``(value - mean) / std``)."""

    channels: tuple[str, ...]
    scaling: str
    mean: tuple[float, ...]
    std: tuple[float, ...]

    def __post_init__(self):
        if not len(self.channels) == len(self.mean) == len(self.std):
            raise ValueError(f"InputSpec: {len(self.channels)} channels with {len(self.mean)} means and "
                             f"{len(self.std)} stds")


def imagenet_input(channels: tuple[str, ...] = ("R", "G", "B"), scaling: str = "uint8 / 255") -> InputSpec:
    """An image input normalised by ImageNet's mean / std
    (:func:`handkit.data.transforms.to_tensor_image`): the detectors', the pose net's, the
    classifier's ``rgb`` stream."""
    return InputSpec(tuple(channels), scaling, tuple(round(float(m), 6) for m in IMAGENET_MEAN),
                     tuple(round(float(s), 6) for s in IMAGENET_STD))


#: The classifier's ``depth`` stream (:func:`handkit.data.gesture_crop.depth_input`).
GESTURE_DEPTH_INPUT = InputSpec(
    ("depth",), "(depth mm - the hand's median depth mm) / (gate_mm / 2) on the hand, 1.0 off it", (0.0,), (1.0,))


def _text(value: Any) -> str:
    """A metadata value as its string: None -> ``none``, a list / tuple -> JSON, a float -> repr."""
    if value is None:
        return "none"
    if isinstance(value, (list, tuple)):
        return json.dumps(list(value))
    if isinstance(value, float):
        return repr(value)
    return str(value)


def graph_metadata(task: str, network: str, input_size: tuple[int, int], inputs: Mapping[str, InputSpec],
                   outputs: Mapping[str, str], settings: Mapping[str, Any]) -> dict[str, str]:
    """The metadata of a ``task`` graph of model class ``network``: ``input_size`` (H, W) px,
    ``inputs`` (name -> :class:`InputSpec`, in graph order), ``outputs`` (name -> meaning, in graph
    order) and ``settings``, keys of ``TASK_KEYS[task]`` (a key left out is absent from the graph,
    and a reader that needs it names it). ValueError on another key."""
    if task not in TASK_KEYS:
        raise ValueError(f"graph_metadata: task must be one of {sorted(TASK_KEYS)}, got {task!r}")
    unknown = sorted(set(settings) - set(TASK_KEYS[task]))
    if unknown:
        raise ValueError(f"graph_metadata: {unknown} are not {task} metadata keys {TASK_KEYS[task]}")
    height, width = input_size
    return {VERSION_KEY: VERSION, "task": task, "network": network, "input_layout": LAYOUT,
            "input_size": f"{height}x{width}", "inputs": json.dumps({n: dataclasses.asdict(s) for n, s in inputs.items()}),
            "outputs": json.dumps(dict(outputs))} | {k: _text(v) for k, v in settings.items()}


@dataclasses.dataclass(frozen=True)
class GraphMetadata:
    """The checked handkit metadata of the graph at ``path`` (:func:`read_metadata`): ``values``
    the raw strings; the common keys parsed (``input_size`` (H, W) px, ``inputs``, ``outputs``
    names in graph order). ``what`` names the setting that gave the file, in errors."""

    path: Path
    what: str
    task: str
    network: str
    input_size: tuple[int, int]
    inputs: dict[str, InputSpec]
    outputs: tuple[str, ...]
    values: dict[str, str]

    def error(self, message: str) -> ValueError:
        return ValueError(f"{self.what}: {self.path}: {message}")

    def square_size(self) -> int:
        """The side S px of a square ``input_size`` (every capture stage feeds square inputs)."""
        height, width = self.input_size
        if height != width:
            raise self.error(f"input_size {height}x{width}: handkit's capture chain feeds square inputs; export it at "
                             "a square size")
        return height

    def number(self, key: str, lo: float, hi: float, integer: bool = False) -> float:
        """The metadata value ``key`` as a finite number in [``lo``, ``hi``] (an integer when
        ``integer``); ValueError naming the file and the key otherwise (finite but absurd values,
        e.g. a crop factor of 1e30, are refused as firmly as non-numbers)."""
        try:
            value = float(self.values[key])
        except ValueError:
            value = float("nan")
        if not np.isfinite(value):
            raise self.error(f"metadata {key}={self.values[key]!r} is not a finite number")
        if not lo <= value <= hi or (integer and value != int(value)):
            kind = "an integer" if integer else "a number"
            raise self.error(f"metadata {key}={self.values[key]!r} is not {kind} in [{lo:g}, {hi:g}]")
        return value

    def names(self, key: str) -> tuple[str, ...]:
        """The metadata value ``key`` as a JSON list of strings (``classes``)."""
        try:
            names = json.loads(self.values[key])
        except json.JSONDecodeError:
            names = None
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise self.error(f"metadata {key}={self.values[key]!r} is not a JSON list of names")
        return tuple(names)

    def check_input(self, name: str, expected: InputSpec) -> None:
        """ValueError naming the file when input ``name`` is not normalised as ``expected`` (what
        handkit's preprocessing applies) or has another number of channels."""
        got = self.inputs[name]
        if len(got.channels) != len(expected.channels) or not (
                np.allclose(got.mean, expected.mean, atol=1e-6) and np.allclose(got.std, expected.std, atol=1e-6)):
            raise self.error(f"input {name!r} expects channels {list(got.channels)} with mean {list(got.mean)} / std "
                             f"{list(got.std)}, but handkit's preprocessing makes {list(expected.channels)} with mean "
                             f"{list(expected.mean)} / std {list(expected.std)}")


def onnx_session(path: str | Path, what: str, options=None):
    """An ONNX Runtime CPU session of the graph at ``path`` (``options``: ONNX Runtime session
    options, default its own); FileNotFoundError naming ``what`` when there is no such file."""
    import onnxruntime as ort

    if not Path(path).is_file():
        raise FileNotFoundError(f"{what}: {path} not found")
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def read_metadata(session, path: str | Path, task: str, what: str,
                  expect: Mapping[str, Any] | None = None) -> GraphMetadata:
    """The handkit metadata of ``session`` (an ONNX Runtime session of the graph at ``path``),
    checked: the version is :data:`VERSION`, the graph is a ``task`` graph, every key of
    :data:`COMMON_KEYS` and ``TASK_KEYS[task]`` is present, the layout is NCHW and the graph's
    inputs (names, channels, H x W) and outputs agree with it. ``expect``: settings the caller
    fixes (metadata key -> value; numbers compare as numbers, None as ``none``), each of which
    the metadata must hold. Every failure is a ValueError naming ``what``, the file and the key."""
    meta = dict(session.get_modelmeta().custom_metadata_map)
    where = f"{what}: {path}"
    if VERSION_KEY not in meta:
        raise ValueError(f"{where} has no handkit metadata (no {VERSION_KEY!r} key): not a handkit-export graph, or "
                         f"one exported before the metadata was versioned; {REEXPORT}")
    if meta[VERSION_KEY] != VERSION:
        raise ValueError(f"{where}: handkit metadata version {meta[VERSION_KEY]!r}; this handkit reads version "
                         f"{VERSION!r}: {REEXPORT} with this handkit")
    if meta.get("task") != task:
        raise ValueError(f"{where} is a {meta.get('task')!r} graph ({meta.get('network')}), not a {task!r} graph")
    missing = [k for k in (*COMMON_KEYS, *TASK_KEYS[task]) if k not in meta]
    if missing:
        raise ValueError(f"{where}: the handkit metadata lacks {missing[0]!r}"
                         + (f" (and {missing[1:]})" if missing[1:] else "") + f"; {REEXPORT}")
    if meta["input_layout"] != LAYOUT:
        raise ValueError(f"{where}: metadata input_layout {meta['input_layout']!r}; handkit feeds {LAYOUT}")
    try:
        height, width = (int(v) for v in meta["input_size"].split("x"))
        inputs = {n: InputSpec(tuple(s["channels"]), s["scaling"], tuple(s["mean"]), tuple(s["std"]))
                  for n, s in json.loads(meta["inputs"]).items()}
        outputs = tuple(json.loads(meta["outputs"]))
    except (ValueError, TypeError, KeyError, AttributeError) as e:
        raise ValueError(f"{where}: unreadable metadata input_size / inputs / outputs ({e}); {REEXPORT}") from None
    graph_inputs = {i.name: i.shape for i in session.get_inputs()}
    if list(graph_inputs) != list(inputs):
        raise ValueError(f"{where}: graph inputs {list(graph_inputs)} differ from its metadata inputs {list(inputs)}")
    for name, shape in graph_inputs.items():
        if list(shape[1:]) != [len(inputs[name].channels), height, width]:
            raise ValueError(f"{where}: graph input {name!r} has shape {shape}, its metadata says "
                             f"{len(inputs[name].channels)} channels of input_size {meta['input_size']}")
    graph_outputs = tuple(o.name for o in session.get_outputs())
    if graph_outputs != outputs:
        raise ValueError(f"{where}: graph outputs {list(graph_outputs)} differ from its metadata outputs {list(outputs)}")
    for key, value in (expect or {}).items():
        if key not in meta:
            raise ValueError(f"{where}: the handkit metadata has no {key!r} to check against {value!r}")
        if not _same(meta[key], value):
            raise ValueError(f"{where}: metadata {key}={meta[key]!r} contradicts the configured {key}={value!r}")
    return GraphMetadata(Path(path), what, task, meta["network"], (height, width), inputs, outputs, meta)


def _same(text: str, value: Any) -> bool:
    """Whether the metadata string ``text`` holds ``value`` (numbers as numbers)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            return float(text) == float(value)
        except ValueError:
            return False
    return text == _text(value)
