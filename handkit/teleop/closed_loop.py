"""Closed-loop perception pilot: rendered RGB-D frames of the pilot's hands -> 3DHandPoseNet + depth -> hand records.

The input is a scripted pilot stream (:func:`handkit.teleop.pilots.move_pilot`): its records are the
ground truth. :func:`render_sequence` draws each frame's hands with the synthetic capsule renderer
(:mod:`handkit.render`; one fixed background, light and camera for the whole sequence);
:func:`perceive_sequence` then, per hand,

1. crops the hand from its box exactly as :class:`handkit.data.datamodule.Pose3DDataset` does
   (``crop_hand`` with the training ``crop_enlarge``, left hands mirrored into right hands when the
   network was trained on ``canonical_side="right"``, ImageNet normalisation);
2. runs the network: normalised root-relative joints x a known reference bone length -> mm;
3. takes the wrist's absolute position from the depth frame: heatmap argmax of the wrist ->
   crop px -> image px -> median depth in a small window -> back-projection with K, plus the
   skin-to-joint-centre depth offset of the wrist;
4. writes a :class:`~handkit.pipeline.records.HandRecord` (score 1: the boxes are given).

Units: mm in the colour camera frame (x right, y down, z forward), image px, seconds.
"""

from __future__ import annotations

import dataclasses
import pickle
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torch import nn

from handkit.codecs.heatmap import from_heatmap_coords
from handkit.data.transforms import crop_hand, mirror_crop, to_tensor_image
from handkit.hand.gestures import GESTURES
from handkit.hand.kinematics import forward_kinematics
from handkit.hand.shape import FOREARM_STUB, WRIST_RADIUS, hand_capsules, palm_faces
from handkit.models import create_model
from handkit.pipeline.records import HandRecord, record_from_kp3d
from handkit.render import LABEL_BODY, SIDE_LABELS, Capsules, compose, mask_box
from handkit.skeleton import REFERENCE_BONES, WRIST

#: Largest distance (mm) a record's joints may be from the rigidly posed gesture preset.
RIGID_TOL_MM = 1.0
#: Sizes of the untrained stand-in network (the CPU preset's 3DHandPoseNet).
UNTRAINED_SIZES = {"cascade": True, "num_stacks": 2, "channels": 32, "hourglass_depth": 3, "input_size": 64,
                   "part_channels": 16, "fc_hidden": 128, "dropout": 0.1}


@dataclasses.dataclass(frozen=True)
class RenderedSequence:
    """Rendered frames of a pilot stream: ``rgb`` (T, H, W, 3) uint8, ``depth`` (T, H, W) uint16 mm
    (0 = invalid), ``K`` (3, 3), ``boxes[side]`` (T, 4) xyxy px of the hand's mask (NaN where not
    visible) and ``truth``, the input records (ground truth, camera mm)."""

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    boxes: dict[str, np.ndarray]
    truth: list[list[HandRecord]]


@dataclasses.dataclass
class PoseEstimator:
    """A 3DHandPoseNet with the crop / normalisation settings it was trained with.

    ``network(images (B, 3, S, S)) -> {"heatmaps": [(B, 21, S/stride, S/stride), ...], "kp3d_norm": (B, 21, 3)}``
    with joints root-relative and divided by the ``scale_bone`` length (the loop re-roots them at the wrist).
    ``trained`` is False for the randomly initialised stand-in.
    """

    network: nn.Module
    input_size: int
    heatmap_stride: int
    crop_enlarge: float
    scale_bone: str
    canonical_side: str | None
    trained: bool
    source: str


def fit_rigid(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kabsch: rotation R (3, 3) and translation t (3,) minimising ``||src @ R.T + t - dst||`` for (N, 3) points."""
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, cd - cs @ rot.T


def framing_intrinsics(points: np.ndarray, size: int, margin_mm: float = 120.0) -> np.ndarray:
    """(3, 3) K of a square ``size`` px camera at the origin whose view holds every (N, 3) mm point
    padded by ``margin_mm`` (the hand's extent around its joints), centred on them."""
    z = points[:, 2]
    if (z <= margin_mm).any():
        raise ValueError(f"framing_intrinsics: points must lie more than {margin_mm} mm in front of the camera")
    lo = ((points[:, :2] - margin_mm) / z[:, None]).min(0)
    hi = ((points[:, :2] + margin_mm) / z[:, None]).max(0)
    focal = size / (hi - lo).max()
    centre = (lo + hi) / 2
    return np.array([[focal, 0.0, (size - 1) / 2 - focal * centre[0]],
                     [0.0, focal, (size - 1) / 2 - focal * centre[1]],
                     [0.0, 0.0, 1.0]])


def render_sequence(frames: Sequence[Sequence[HandRecord]], gesture: str, image_size: int = 128,
                    seed: int = 0) -> RenderedSequence:
    """Render every frame's hands (with a forearm stub, as the training crops have) at ``image_size``².

    Each record must be the ``gesture`` preset (scale 1) posed rigidly, as the scripted move pilots
    write them; raises naming the frame otherwise. The same seed draws the background, light and
    sensor noise of every frame, so only the hands move.
    """
    if gesture not in GESTURES:
        raise ValueError(f"render_sequence: unknown gesture {gesture!r}, known: {sorted(GESTURES)}")
    recs = [r for f in frames for r in f]
    if not recs:
        raise ValueError("render_sequence: the stream holds no hand")
    K = framing_intrinsics(np.concatenate([r.kp3d for r in recs]), image_size)
    geometry = {}
    for side in sorted({r.side for r in recs}):
        local, bone_frames = forward_kinematics(GESTURES[gesture], side=side)
        geometry[side] = (local, hand_capsules(local, bone_frames, 1.0, side), palm_faces(1.0, side))
    skin = np.array([0.87, 0.67, 0.54])
    forearm_end, forearm_r0, forearm_r1 = FOREARM_STUB
    rgb, depth = [], []
    boxes = {side: np.full((len(frames), 4), np.nan) for side in geometry}
    for i, recs in enumerate(frames):
        if not recs:
            raise ValueError(f"render_sequence: frame {i} holds no hand (render the undisturbed stream)")
        caps = Capsules()
        for rec in recs:
            local, (a, b, ra, rb, _), faces = geometry[rec.side]
            rot, t = fit_rigid(local, rec.kp3d)
            residual = np.abs(local @ rot.T + t - rec.kp3d).max()
            if residual > RIGID_TOL_MM:
                raise ValueError(f"render_sequence: frame {i} {rec.side} hand is not the rigid {gesture!r} "
                                 f"preset (off by {residual:.1f} mm)")
            caps.add(a @ rot.T + t, b @ rot.T + t, ra, rb, skin, SIDE_LABELS[rec.side])
            for face in faces:
                caps.add_polygon(face @ rot.T + t, skin, SIDE_LABELS[rec.side])
            caps.add(t, forearm_end @ rot.T + t, forearm_r0, forearm_r1, skin * 0.8, LABEL_BODY)
        image, dep, mask, _ = compose(np.random.default_rng(seed), caps, K, image_size, image_size)
        rgb.append(image)
        depth.append(dep)
        for side in geometry:
            box = mask_box(mask, SIDE_LABELS[side])
            if box is not None:
                boxes[side][i] = box
    return RenderedSequence(np.stack(rgb), np.stack(depth), K, boxes, [list(f) for f in frames])


def untrained_estimator(seed: int = 0, crop_enlarge: float = 1.2) -> PoseEstimator:
    """A randomly initialised CPU-preset 3DHandPoseNet (64² crops): a stand-in that makes the loop run."""
    torch.manual_seed(seed)
    net = create_model("pose3dnet", **UNTRAINED_SIZES)
    return PoseEstimator(net.eval(), UNTRAINED_SIZES["input_size"], net.heatmap_stride, crop_enlarge,
                         "middle_mcp_pip", "right", trained=False, source="untrained")


def load_estimator(ckpt_path: str | Path) -> PoseEstimator:
    """Load the network of a :class:`~handkit.tasks.pose3d.Pose3DTask` checkpoint with the crop settings of its run.

    The run's ``config.yaml`` (written by ``handkit-train``, in a folder above the checkpoint)
    rebuilds the network (which knows its heatmap stride) and gives the data settings (input size,
    crop enlargement, canonical side) and the target normalisation (scale bone). Only the network's weights
    (``model.*`` of the task's state dict) are loaded, strictly.

    The file is read with ``torch.load(weights_only=True)``, as ``handkit-eval`` / ``handkit-export``
    do: tensors and plain containers / numbers / strings only, so a crafted checkpoint cannot run
    code here. A Lightning checkpoint of this project (state dict, optimiser and scheduler states,
    loop and callback states, plain hyper-parameters) loads that way; anything else is refused.
    """
    ckpt = Path(ckpt_path)
    if not ckpt.is_file():
        raise FileNotFoundError(f"pilot.ckpt_path: {ckpt} not found")
    config = next((p / "config.yaml" for p in ckpt.resolve().parents if (p / "config.yaml").is_file()), None)
    if config is None:
        raise FileNotFoundError(f"pilot.ckpt_path: no config.yaml in any folder above {ckpt}")
    run = OmegaConf.to_container(OmegaConf.load(config), resolve=True)
    net = create_model(**{k: v for k, v in run["model"].items() if k != "_target_"})
    try:
        saved = torch.load(ckpt, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        raise ValueError(
            f"pilot.ckpt_path: {ckpt} holds objects other than tensors and plain containers; refusing to "
            f"unpickle it (torch.load weights_only=True): {str(e).splitlines()[0]}"
        ) from e
    except (RuntimeError, EOFError, OSError) as e:
        raise ValueError(f"pilot.ckpt_path: {ckpt} is not a readable torch checkpoint ({e})") from e
    state = saved.get("state_dict") if isinstance(saved, dict) else None
    weights = {k.removeprefix("model."): v for k, v in (state or {}).items() if k.startswith("model.")}
    if not weights:
        raise ValueError(f"pilot.ckpt_path: {ckpt} has no 'state_dict' with 'model.*' weights "
                         "(not a handkit Pose3DTask checkpoint)")
    net.load_state_dict(weights)
    data = run["data"]
    return PoseEstimator(net.eval(), int(data["input_size"]), int(net.heatmap_stride), float(data["crop_enlarge"]),
                         data["scale_bone"], data.get("canonical_side"), trained=True, source=str(ckpt.resolve()))


def reference_bone_mm(bone: str) -> float:
    """Length (mm) of the reference bone ``bone`` of the pilot's hand (the synthetic hand at scale 1;
    with a real pilot, a calibrated measurement)."""
    joints, _ = forward_kinematics(np.zeros((5, 4)))
    i, j = REFERENCE_BONES[bone]
    return float(np.linalg.norm(joints[i] - joints[j]))


def depth_at(depth: np.ndarray, uv: np.ndarray, window: int, near_mm: float, gap_mm: float) -> float:
    """Median depth (mm) of the ``window``² pixels around ``uv`` (2,) px that are valid (non-zero) and
    within ``gap_mm`` behind ``near_mm`` (the hand's nearest surface: background pixels are left out);
    NaN if none."""
    h, w = depth.shape
    r = window // 2
    u, v = int(np.rint(uv[0])), int(np.rint(uv[1]))
    patch = depth[max(v - r, 0): min(v + r + 1, h), max(u - r, 0): min(u + r + 1, w)]
    valid = patch[(patch > 0) & (patch <= near_mm + gap_mm)]
    return float(np.median(valid)) if valid.size else float("nan")


def nearest_surface_mm(depth: np.ndarray, box: np.ndarray, percentile: float = 5.0) -> float:
    """Depth (mm) of the nearest surface inside the xyxy ``box``: a low percentile of its valid pixels."""
    h, w = depth.shape
    x0, y0 = max(int(np.floor(box[0])), 0), max(int(np.floor(box[1])), 0)
    x1, y1 = min(int(np.ceil(box[2])), w), min(int(np.ceil(box[3])), h)
    patch = depth[y0:y1, x0:x1]
    valid = patch[patch > 0]
    return float(np.percentile(valid, percentile)) if valid.size else float("nan")


def back_project(uv: np.ndarray, z: float, K: np.ndarray) -> np.ndarray:
    """Pixel (2,) at depth z mm -> camera-frame point (3,) mm: x = (u - cx) z / fx."""
    return np.array([(uv[0] - K[0, 2]) * z / K[0, 0], (uv[1] - K[1, 2]) * z / K[1, 1], z])


@torch.no_grad()
def _predict(estimator: PoseEstimator, crops: np.ndarray, batch: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Crops (N, S, S, 3) uint8 -> (normalised joints (N, 21, 3), wrist heatmap argmax (N, 2) in crop px)."""
    joints, wrist = [], []
    for k in range(0, len(crops), batch):
        x = torch.from_numpy(np.stack([to_tensor_image(c) for c in crops[k: k + batch]]))
        out = estimator.network(x)
        heat = out["heatmaps"][-1][:, WRIST]  # (B, h, w)
        flat = heat.flatten(1).argmax(1)
        xy = torch.stack([flat % heat.shape[-1], flat // heat.shape[-1]], -1).double().numpy()
        wrist.append(from_heatmap_coords(xy, estimator.heatmap_stride))
        joints.append(out["kp3d_norm"].double().numpy())
    return np.concatenate(joints), np.concatenate(wrist)


def perceive_sequence(seq: RenderedSequence, estimator: PoseEstimator, gesture: str | None = None,
                      depth_window: int = 5, depth_gap_mm: float = 100.0,
                      wrist_depth_offset_mm: float = WRIST_RADIUS) -> tuple[list[list[HandRecord]], dict[str, float]]:
    """Estimate every visible hand of ``seq`` -> (record stream, perception errors vs the rendered truth).

    The wrist depth is the median over ``depth_window``² pixels around the predicted wrist, of those
    at most ``depth_gap_mm`` behind the nearest surface in the hand's box, plus
    ``wrist_depth_offset_mm`` (skin to joint centre). A hand without a box or without such depth
    around its predicted wrist gives no record (the mapping holds that arm). ``gesture`` is written
    into every record (the pilot's known gesture, for the semantic mapping mode).

    Errors over the estimated hands, mm: ``wrist_err_{mean,max}_mm`` (absolute wrist position),
    ``pose_epe_mm`` (wrist-relative joints), ``abs_epe_mm`` (absolute joints), plus
    ``hands_estimated`` / ``hands_missed``.
    """
    size, bone = estimator.input_size, reference_bone_mm(estimator.scale_bone)
    jobs, crops, affines = [], [], []
    for i, recs in enumerate(seq.truth):
        for rec in recs:
            box = seq.boxes[rec.side][i]
            if not np.isfinite(box).all():
                continue
            crop, _, affine = crop_hand(seq.rgb[i], np.zeros((0, 2)), box, size, estimator.crop_enlarge)
            mirrored = estimator.canonical_side is not None and rec.side != estimator.canonical_side
            if mirrored:
                crop, _ = mirror_crop(crop, np.zeros((0, 2)))
            jobs.append((i, rec, mirrored))
            crops.append(crop)
            affines.append(affine)
    stream: list[list[HandRecord]] = [[] for _ in seq.truth]
    errors: dict[str, list[float]] = {"wrist": [], "pose": [], "abs": []}
    if jobs:
        norm, wrist_crop = _predict(estimator, np.stack(crops))
        for (i, rec, mirrored), joints, uv, affine in zip(jobs, norm, wrist_crop, affines):
            if mirrored:
                joints = joints * [-1.0, 1.0, 1.0]
                uv = np.array([size - 1 - uv[0], uv[1]])
            uv_image = (uv - affine[:, 2]) / np.diag(affine[:, :2])  # the crop affine is a scale + shift
            near = nearest_surface_mm(seq.depth[i], seq.boxes[rec.side][i])
            z = depth_at(seq.depth[i], uv_image, depth_window, near, depth_gap_mm)
            if not np.isfinite(z):
                continue
            wrist = back_project(uv_image, z + wrist_depth_offset_mm, seq.K)
            rel = joints * bone
            rel = rel - rel[WRIST]
            est = record_from_kp3d(i, rec.t, rec.side, rel + wrist, score=1.0, gesture=gesture)
            stream[i].append(est)
            errors["wrist"].append(float(np.linalg.norm(est.wrist - rec.wrist)))
            errors["pose"].append(float(np.linalg.norm(est.kp3d_rel - rec.kp3d_rel, axis=-1).mean()))
            errors["abs"].append(float(np.linalg.norm(est.kp3d - rec.kp3d, axis=-1).mean()))
    total = sum(len(f) for f in seq.truth)
    done = len(errors["wrist"])
    metrics: dict[str, float] = {"hands_estimated": done, "hands_missed": total - done}
    if done:
        metrics |= {
            "wrist_err_mean_mm": float(np.mean(errors["wrist"])),
            "wrist_err_max_mm": float(np.max(errors["wrist"])),
            "pose_epe_mm": float(np.mean(errors["pose"])),
            "abs_epe_mm": float(np.mean(errors["abs"])),
        }
    return stream, metrics

