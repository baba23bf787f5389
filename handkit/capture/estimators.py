"""The trained handkit networks as capture stages: a hand :class:`Detector` (checkpoint or ONNX)
and a :class:`PoseEstimator` (3DHandPoseNet), with the crop step shared with training.

Detector input: the frame letterboxed as the detection DataModule does for evaluation, RGB
bilinear and depth nearest, then the run's RGB-D early fusion (:class:`handkit.data.fusion.RGBDFusion`,
``data.fusion`` / ``d_min`` / ``d_max`` / ``invalid_depth``: :func:`~handkit.data.fusion.fusion_from_settings`), then ImageNet
normalisation: the input the network was trained on.

Crop step: a hand box -> the square crop :func:`handkit.data.transforms.crop_hand` makes for
training (``crop_enlarge`` of the run), left hands mirrored into right hands when the network was
trained on ``canonical_side="right"``, ImageNet normalisation; :func:`crop_to_image` maps crop
pixels back. Units: image / crop px (pixel centres at integers), mm.

An exported ``.onnx`` network runs on ONNX Runtime with NumPy arrays end to end: torch, timm and
Lightning are imported only for a training checkpoint (``.ckpt``), so a capture with the shipped
models starts without them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from handkit.codecs.heatmap_grid import from_heatmap_coords
from handkit.data.fusion import RGBDFusion, fusion_from_settings
from handkit.data.transforms import (
    crop_hand,
    letterbox_affine,
    mirror_crop,
    to_tensor_image,
    warp_boxes,
    warp_rgbd,
)
from handkit.hand.kinematics import forward_kinematics
from handkit.onnx_metadata import DETECTOR_CLASSES, imagenet_input, onnx_session, read_metadata
from handkit.pretrained import check_if_pretrained
from handkit.skeleton import REFERENCE_BONES, WRIST

#: Largest crop enlargement (box side -> crop side) accepted from a graph's metadata.
MAX_CROP_ENLARGE = 4.0
#: Sizes of the untrained stand-in pose network (the CPU preset's 3DHandPoseNet).
UNTRAINED_SIZES = {"cascade": True, "num_stacks": 2, "channels": 32, "hourglass_depth": 3, "input_size": 64,
                   "part_channels": 16, "fc_hidden": 128, "dropout": 0.1}


# --------------------------------------------------------------------------- detector
def detector_input(rgb: np.ndarray, depth: np.ndarray | None, affine: np.ndarray, size: int,
                   fusion: RGBDFusion) -> np.ndarray:
    """The detection DataModule's evaluation input of one frame: rgb (H, W, 3) uint8 and depth
    (H, W) mm (None for an rgb ``fusion``) warped by ``affine`` into ``size``²
    (:func:`~handkit.data.transforms.warp_rgbd`, as training does), then ``fusion`` ->
    (size, size, 3) uint8."""
    return fusion(*warp_rgbd(rgb, depth, affine, size))


@dataclasses.dataclass
class Detector:
    """A CenterNet-family hand detector on whole frames.

    ``detect(rgb (H, W, 3) uint8, depth (H, W) mm or None)`` makes the network's input as the
    detection DataModule does for evaluation (:func:`detector_input`: letterbox into
    ``input_size``², then the run's RGB-D ``fusion``; depth is needed unless ``fusion.mode`` is
    ``rgb``, and ignored then), runs the network + decoding (torch, or ONNX Runtime for an exported
    ``.onnx``), keeps the detections scoring >= ``score_threshold`` and returns ``boxes`` (N, 4)
    xyxy image px, ``scores`` (N,), ``sides`` (N,) int (0 left, 1 right, -1 unknown: DuHandLocNet's
    body assignment, else the class of a two-class head, else unknown).
    """

    input_size: int
    score_threshold: float
    source: str
    _run: object = dataclasses.field(repr=False)
    fusion: RGBDFusion = dataclasses.field(default_factory=RGBDFusion)

    def detect(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"detector {self.source}: rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        if not self.fusion.needs_depth:
            depth = None
        elif depth is None:
            raise ValueError(
                f"detector {self.source}: trained on RGB-D fusion {self.fusion.mode!r} (data.fusion), which needs "
                "the frame's depth (H, W) mm; detect() got depth=None (a source without depth cannot feed it)"
            )
        elif np.shape(depth) != rgb.shape[:2]:
            raise ValueError(f"detector {self.source}: depth {np.shape(depth)} does not match rgb {rgb.shape[:2]} "
                             f"(fusion {self.fusion.mode!r} needs depth registered to the colour image)")
        affine = letterbox_affine(rgb.shape[1], rgb.shape[0], self.input_size)
        image = detector_input(rgb, depth, affine, self.input_size, self.fusion)
        boxes, scores, sides = self._run(to_tensor_image(image)[None])
        keep = scores >= self.score_threshold
        inverse = np.linalg.inv(np.vstack([affine, [0.0, 0.0, 1.0]]))[:2]
        return warp_boxes(inverse, boxes[keep]), scores[keep], sides[keep]


def load_detector(path: str | Path, score_threshold: float = 0.3, top_k: int = 10,
                  precision: str = "fp32", channels_last: bool = False,
                  expect: Mapping[str, Any] | None = None) -> Detector:
    """A :class:`Detector` from a detection training checkpoint (``.ckpt``, torch on the
    :func:`~handkit.inference.inference_path` of ``precision`` / ``channels_last``; the RGB-D fusion of its run's ``data`` config) or an
    ``handkit-export`` ONNX file (``.onnx``, ONNX Runtime; its own top-k; input size, classes and
    fusion from its handkit metadata, :func:`~handkit.onnx_metadata.read_metadata`, which
    ``expect``, settings the caller fixes, e.g. ``{"fusion": "fusion3"}``, must agree with).
    A shipped model (:mod:`handkit.pretrained`) is sha256-checked first."""
    check_if_pretrained(path)
    path = Path(path)
    if path.suffix == ".onnx":
        what = "detector"
        session = onnx_session(path, what)
        meta = read_metadata(session, path, "detection", what, expect)
        (name,) = meta.inputs
        meta.check_input(name, imagenet_input())
        classes = meta.names("classes")
        if classes not in DETECTOR_CLASSES.values():
            raise meta.error(f"metadata classes {list(classes)} are none of {list(DETECTOR_CLASSES.values())}")
        fusion = fusion_from_settings(meta.values, f"{what}: {path} (ONNX metadata)", prefix="")

        def run_onnx(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            out = dict(zip(meta.outputs, session.run(None, {name: x})))
            sides = (out["sides"] if "sides" in out else out["classes"] if classes == DETECTOR_CLASSES[2]
                     else np.full_like(out["classes"], -1))
            return out["boxes"][0], out["scores"][0], sides[0]

        return Detector(meta.square_size(), score_threshold, str(path.resolve()), run_onnx, fusion)
    import torch  # a training checkpoint: torch and the network code

    from handkit.checkpoints import load_run_network
    from handkit.inference import inference_path

    execution = inference_path(precision, channels_last, "detector")  # checked before loading
    net, run = load_run_network(path, "detector")
    fusion = fusion_from_settings(run.get("data"), f"detector: {path} (run config.yaml)")
    from handkit.export import DetectorWithDecoding

    wrapper = DetectorWithDecoding(execution.prepare(net), top_k).eval()  # decodes the maps in fp32

    @torch.no_grad()
    def run_torch(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = dict(zip(wrapper.output_names, wrapper(execution.inputs(torch.from_numpy(x)))))
        classes = out["classes"]
        sides = out.get("sides", classes if net.num_classes == 2 else torch.full_like(classes, -1))
        return out["boxes"][0].numpy(), out["scores"][0].numpy(), sides[0].numpy()

    return Detector(int(net.input_size), score_threshold, str(path.resolve()), run_torch, fusion)


# --------------------------------------------------------------------------- 3D pose
def reference_bone_mm(bone: str) -> float:
    """Length (mm) of the reference bone ``bone`` of the project's hand model at scale 1 (the prior
    that turns normalised joints into mm when the pilot's hand was not measured)."""
    joints, _ = forward_kinematics(np.zeros((5, 4)))
    i, j = REFERENCE_BONES[bone]
    return float(np.linalg.norm(joints[i] - joints[j]))


def crop_to_image(uv: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """(..., 2) crop px -> image px; the inverse of a :func:`~handkit.data.transforms.crop_hand`
    affine (a scale + shift)."""
    return (uv - affine[:, 2]) / np.diag(affine[:, :2])


@dataclasses.dataclass
class PoseEstimator:
    """A 3DHandPoseNet with the crop / normalisation settings it was trained with.

    ``network(images (B, 3, S, S) float32 array) -> {"heatmaps": (B, 21, S/stride, S/stride),
    "kp3d_norm": (B, 21, 3)}`` (NumPy arrays; the last stack's heatmaps) with joints root-relative
    and divided by the ``scale_bone`` length: an :class:`OnnxPoseNetwork` or a
    :class:`TorchPoseNetwork`. ``trained`` is False for the randomly initialised stand-in.
    ``inference``: the network's execution path, as recorded beside a result.
    """

    network: Any
    input_size: int
    heatmap_stride: int
    crop_enlarge: float
    scale_bone: str
    canonical_side: str | None
    trained: bool
    source: str
    inference: str = "onnxruntime"

    def crops(self, rgb: np.ndarray, boxes: np.ndarray, sides: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The network's crops of the hands ``boxes`` (N, 4) image px of sides ``sides`` ->
        (crops (N, S, S, 3) uint8, affines (N, 2, 3), mirrored (N,) bool). A hand of unknown side is
        not mirrored (treated as the canonical side)."""
        crops, affines, mirrored = [], [], []
        for box, side in zip(boxes, sides):
            crop, _, affine = crop_hand(rgb, np.zeros((0, 2)), box, self.input_size, self.crop_enlarge)
            flip = self.canonical_side is not None and side in ("left", "right") and side != self.canonical_side
            if flip:
                crop, _ = mirror_crop(crop, np.zeros((0, 2)))
            crops.append(crop)
            affines.append(affine)
            mirrored.append(flip)
        size = self.input_size
        return (np.stack(crops) if crops else np.zeros((0, size, size, 3), np.uint8),
                np.stack(affines) if affines else np.zeros((0, 2, 3)), np.array(mirrored, bool))

    def predict(self, crops: np.ndarray, batch: int = 64) -> tuple[np.ndarray, np.ndarray]:
        """Crops (N, S, S, 3) uint8 -> (normalised root-relative joints (N, 21, 3), heatmap-argmax
        joints (N, 21, 2) crop px), both as seen in the (possibly mirrored) crop."""
        joints, uv = [np.zeros((0, 21, 3))], [np.zeros((0, 21, 2))]
        for k in range(0, len(crops), batch):
            out = self.network(np.stack([to_tensor_image(c) for c in crops[k: k + batch]]))
            heat = np.asarray(out["heatmaps"])  # (B, 21, h, w)
            flat = heat.reshape(*heat.shape[:2], -1).argmax(-1)  # the first maximum, as torch's argmax
            xy = np.stack([flat % heat.shape[-1], flat // heat.shape[-1]], -1).astype(np.float64)
            uv.append(from_heatmap_coords(xy, self.heatmap_stride))
            joints.append(np.asarray(out["kp3d_norm"], np.float64))
        return np.concatenate(joints), np.concatenate(uv)

    def lift(self, norm: np.ndarray, uv: np.ndarray, affines: np.ndarray, mirrored: np.ndarray,
             bone_mm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict`'s outputs of :meth:`crops` -> (kp3d_rel (N, 21, 3) mm, wrist at the origin,
        in the camera's axes; kp2d (N, 21, 2) image px), undoing the mirror. ``bone_mm``: the
        pilot's reference-bone length (default :func:`reference_bone_mm`, the hand model's)."""
        size = self.input_size
        norm = np.where(mirrored[:, None, None], norm * [-1.0, 1.0, 1.0], norm)
        uv = np.where(mirrored[:, None, None], np.stack([size - 1 - uv[..., 0], uv[..., 1]], -1), uv)
        rel = norm * (reference_bone_mm(self.scale_bone) if bone_mm is None else bone_mm)
        kp2d = np.stack([crop_to_image(p, a) for p, a in zip(uv, affines)]) if len(uv) else uv
        return rel - rel[:, WRIST: WRIST + 1], kp2d

    def estimate(self, rgb: np.ndarray, boxes: np.ndarray, sides: list[str],
                 bone_mm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """3D pose of the hands ``boxes`` (N, 4) of sides ``sides`` in one frame (one batch) ->
        (kp3d_rel (N, 21, 3) mm, kp2d (N, 21, 2) image px); see :meth:`lift`."""
        crops, affines, mirrored = self.crops(rgb, boxes, sides)
        norm, uv = self.predict(crops)
        return self.lift(norm, uv, affines, mirrored, bone_mm)


def untrained_estimator(seed: int = 0, crop_enlarge: float = 1.2) -> PoseEstimator:
    """A randomly initialised CPU-preset 3DHandPoseNet (64² crops): a stand-in that makes the loop run."""
    import torch

    from handkit.inference import InferencePath
    from handkit.models import create_model

    torch.manual_seed(seed)
    net = create_model("pose3dnet", **UNTRAINED_SIZES)
    return PoseEstimator(TorchPoseNetwork(net.eval(), InferencePath()), UNTRAINED_SIZES["input_size"],
                         net.heatmap_stride, crop_enlarge, "middle_mcp_pip", "right", trained=False,
                         source="untrained", inference=str(InferencePath()))


class TorchPoseNetwork:
    """A torch 3DHandPoseNet on its execution path (:class:`~handkit.inference.InferencePath`,
    already :meth:`~handkit.inference.InferencePath.prepare`-d), called as :class:`OnnxPoseNetwork` is:
    NumPy arrays in and out, the last stack's heatmaps. ``module``: the ``nn.Module`` itself."""

    def __init__(self, module, execution):
        self.module, self.execution = module, execution

    def __call__(self, images: np.ndarray) -> dict[str, np.ndarray]:
        import torch

        with torch.no_grad():
            out = self.execution.run(self.module, torch.from_numpy(np.ascontiguousarray(images)))
        return {"heatmaps": out["heatmaps"][-1].numpy(), "kp3d_norm": out["kp3d_norm"].numpy()}


class OnnxPoseNetwork:
    """An ONNX Runtime session of a ``handkit-export`` 3DHandPoseNet graph: ``(images (B, 3, S, S)
    float32 array)`` -> ``{"heatmaps": (B, 21, S/4, S/4), "kp3d_norm": (B, 21, 3)}``. ``options``:
    ONNX Runtime session options (default: its own)."""

    def __init__(self, path: Path, options=None):
        self.session = onnx_session(path, "pose graph", options)
        self.input = self.session.get_inputs()[0].name

    def __call__(self, images: np.ndarray) -> dict[str, np.ndarray]:
        kp3d, heat = self.session.run(["kp3d_norm", "heatmaps"],
                                      {self.input: np.ascontiguousarray(images, np.float32)})
        return {"heatmaps": heat, "kp3d_norm": kp3d}


def _load_pose_onnx(path: Path, what: str, expect: Mapping[str, Any] | None) -> PoseEstimator:
    if not path.is_file():
        raise FileNotFoundError(f"{what}: {path} not found")
    net = OnnxPoseNetwork(path)
    meta = read_metadata(net.session, path, "pose3d", what, expect)
    meta.check_input(net.input, imagenet_input())
    scale_bone, side = meta.values["scale_bone"], meta.values["canonical_side"]
    if scale_bone not in REFERENCE_BONES:
        raise meta.error(f"metadata scale_bone {scale_bone!r} is not one of {sorted(REFERENCE_BONES)}")
    if side not in ("left", "right", "none"):
        raise meta.error(f"metadata canonical_side {side!r} is not left, right or none")
    size = meta.square_size()
    stride = int(meta.number("heatmap_stride", 1, size, integer=True))
    heat = {o.name: o for o in net.session.get_outputs()}.get("heatmaps")
    heat_side = heat.shape[-1] if heat is not None and len(heat.shape) == 4 else None  # (B, 21, h, w)
    if isinstance(heat_side, int) and heat_side * stride != size:
        raise meta.error(f"metadata heatmap_stride={stride} does not fit the graph: its {heat_side} px heatmaps "
                         f"x {stride} != the {size} px input")
    return PoseEstimator(net, size, stride, meta.number("crop_enlarge", 1.0, MAX_CROP_ENLARGE), scale_bone,
                         None if side == "none" else side, trained=True, source=str(path.resolve()))


def load_estimator(ckpt_path: str | Path, precision: str = "fp32", what: str = "pose checkpoint",
                   channels_last: bool = False, expect: Mapping[str, Any] | None = None) -> PoseEstimator:
    """The network of a :class:`~handkit.tasks.pose3d.Pose3DTask` checkpoint (:func:`load_run_network`;
    ``what`` names the setting in errors) with its run's crop settings (input size, crop
    enlargement, canonical side, scale bone), run on the
    :func:`~handkit.inference.inference_path` of ``precision`` / ``channels_last``; or its
    ``handkit-export`` graph (``.onnx``: the settings from its handkit metadata,
    :func:`~handkit.onnx_metadata.read_metadata`, which ``expect``, settings the caller fixes,
    must agree with; ONNX Runtime; precision and channels_last do not apply). A shipped model
    (:mod:`handkit.pretrained`) is sha256-checked first."""
    check_if_pretrained(ckpt_path)
    if Path(ckpt_path).suffix == ".onnx":
        return _load_pose_onnx(Path(ckpt_path), what, expect)
    from handkit.checkpoints import load_run_network  # a training checkpoint: torch and the network code
    from handkit.inference import inference_path

    execution = inference_path(precision, channels_last, what)
    net, run = load_run_network(ckpt_path, what)
    execution.prepare(net)
    data = run["data"]
    return PoseEstimator(TorchPoseNetwork(net, execution), int(data["input_size"]), int(net.heatmap_stride),
                         float(data["crop_enlarge"]), data["scale_bone"], data.get("canonical_side"), trained=True,
                         source=str(Path(ckpt_path).resolve()), inference=str(execution))
