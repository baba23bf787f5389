"""Write a synthetic RGB-D hand dataset folder in the unified format (:mod:`handkit.data.schema`).

Per sample ``i`` every random draw comes from ``numpy.random.default_rng([seed, i])``, so a sample
depends only on (seed, i, kind, image_size): the same seed gives byte-identical tables and images,
and the first n samples of a larger dataset equal a smaller one. The split is the first draw.

Labels: kp2d is the exact pinhole projection of kp3d (colour camera, mm); kp2d_state 2 where the
z-buffer shows the joint's own hand at its surface depth, else 1 (occluded or outside the image);
kp3d_state 2 where kp2d_state is 2, else 3. Boxes are the tight extent of the hand's mask pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from rich.progress import track

from handkit.checks import check_number
from handkit.data import schema
from handkit.data.synth.render import RENDERERS, Frame, render_crop, render_scene
from handkit.hand.gestures import GESTURE_NAMES, GESTURE_VOCAB
from handkit.skeleton import BODY_FORMAT

#: crops: one hand per image, gesture drawn at random; gestures: the same crops with the presets
#: taken in turn (sample i holds preset i mod 12, so every class has the same count) for the
#: gesture classifier; scenes: an upper body with two hands.
KINDS = ("crops", "gestures", "scenes")
CROP_KINDS = ("crops", "gestures")
#: PNG settings picked for speed (zlib level 1, "up" row filter; Huffman-only for the noisy RGB).
_PNG_RGB = [
    cv2.IMWRITE_PNG_COMPRESSION,
    1,
    cv2.IMWRITE_PNG_FILTER,
    cv2.IMWRITE_PNG_FILTER_UP,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
]
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]


def _split(u: float, fractions: Sequence[float]) -> str:
    f = np.asarray(fractions, np.float64)
    if f.shape != (3,) or (f < 0).any() or f.sum() <= 0:
        raise ValueError(f"split_fractions must be 3 non-negative numbers, got {fractions!r}")
    edges = np.cumsum(f / f.sum())
    return ("train", "val", "test")[min(int(np.searchsorted(edges, u, side="right")), 2)]


def _records(
    frame: Frame, dataset: str, index: int, split: str, kind: str
) -> tuple[dict, list[dict], dict | None]:
    sid = f"{dataset}/{index:06d}"
    name = f"{index:06d}.png"
    h, w = frame.mask.shape
    sample = {
        "sample_id": sid,
        "dataset": dataset,
        "split": split,
        "sequence": None,
        "frame_index": index,
        "image_path": f"images/{name}",
        "image_width": w,
        "image_height": h,
        "depth_path": f"depth/{name}",
        "depth_encoding": "uint16_mm",
        "depth_width": w,
        "depth_height": h,
        "mask_path": f"mask/{name}",
        "K": frame.K,
        "K_depth": frame.K,
        "T_depth_to_color": np.eye(4),
        "gesture": frame.hands[0].gesture if kind in CROP_KINDS else None,
        "gesture_vocab": GESTURE_VOCAB,
    }
    body_id = index if frame.body is not None else None
    instances = [
        {
            "sample_id": sid,
            "instance_id": k,
            "hand_side": hand.side,
            "side_source": "synthetic",
            "bbox_xyxy": hand.box,
            "bbox_source": "synthetic",
            "kp2d": hand.kp2d,
            "kp2d_state": hand.kp2d_state,
            "kp3d": hand.kp3d,
            "kp3d_state": np.where(
                hand.kp2d_state == schema.STATE_VISIBLE, schema.STATE_VISIBLE, schema.STATE_UNKNOWN_VISIBILITY
            ).astype(np.uint8),
            "kp3d_frame": "color_camera",
            "gesture": hand.gesture,
            "is_difficult": False,
            "body_id": body_id,
        }
        for k, hand in enumerate(frame.hands)
    ]
    body = None
    if frame.body is not None:
        body = {
            "body_id": body_id,
            "sample_id": sid,
            "format": BODY_FORMAT,
            "kp2d": frame.body["kp2d"],
            "kp2d_state": frame.body["kp2d_state"],
            "kp3d": frame.body["kp3d"],
        }
    return sample, instances, body


def render_sample(
    seed: int,
    index: int,
    kind: str = "crops",
    image_size: int = 256,
    split_fractions: Sequence[float] = (0.8, 0.1, 0.1),
    max_tilt_deg: float | None = None,
    renderer: str = "capsule",
) -> tuple[str, Frame]:
    """Render sample ``index`` of the dataset with ``seed`` -> (split, frame); no files written.
    ``renderer``: "capsule" or "mesh" (:mod:`handkit.data.synth.render`)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    rng = np.random.default_rng([seed, index])
    split = _split(rng.random(), split_fractions)
    if kind == "scenes":
        return split, render_scene(rng, image_size, renderer=renderer)
    gesture = GESTURE_NAMES[index % len(GESTURE_NAMES)] if kind == "gestures" else None
    return split, render_crop(rng, image_size, max_tilt_deg, gesture, renderer)


#: largest synthetic image side, px (a 4096 px RGB-D sample is about 100 MB of PNGs), and sample count
MAX_IMAGE_SIZE = 4096
MAX_SAMPLES = 10_000_000


def check_synth_settings(n: int, kind: str, image_size: int, max_tilt_deg: float | None,
                         renderer: str = "capsule") -> None:
    """ValueError naming the setting when a synthetic-data setting is out of range."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")
    check_number("n (number of samples)", n, 1, MAX_SAMPLES, integer=True)
    check_number("image_size (px)", image_size, 32, MAX_IMAGE_SIZE, integer=True)
    if max_tilt_deg is not None:
        check_number("max_tilt_deg", max_tilt_deg, 0.0, 180.0)
    if max_tilt_deg is not None and kind not in CROP_KINDS:
        raise ValueError(f"max_tilt_deg applies to kinds {CROP_KINDS} only, not {kind!r}")


def generate_dataset(
    out: str | Path,
    n: int,
    seed: int = 0,
    kind: str = "crops",
    image_size: int = 256,
    split_fractions: Sequence[float] = (0.8, 0.1, 0.1),
    max_tilt_deg: float | None = None,
    renderer: str = "capsule",
    progress: bool = True,
    force: bool = False,
) -> Path:
    """Generate ``n`` samples of ``kind`` ("crops": one hand per image; "gestures": one hand per
    image, the presets in turn; "scenes": upper body + two hands, bodies table) as image_size x image_size RGB / uint16 mm depth / label-mask PNGs, and
    write the dataset folder ``out`` atomically. Returns the folder path.

    max_tilt_deg (crops, gestures): None draws hand orientations uniformly over all rotations; a number
    limits them to palm / back views tilted at most that much (an easier set for short CPU runs).
    renderer: "capsule" (fast, flat) or "mesh" (skinned hands, lights, shadows, textured clutter,
    a camera pipeline: the realistic training data), see :mod:`handkit.data.synth.render`.
    ``out`` must be absent, empty or an earlier handkit output (``force`` replaces any folder).
    """
    check_synth_settings(n, kind, image_size, max_tilt_deg, renderer)
    _split(0.0, split_fractions)
    dataset = f"synth_{kind}"
    samples, instances, bodies = [], [], []
    with schema.atomic_dataset_dir(out, "handkit-data synth", force=force) as tmp:
        for sub in ("images", "depth", "mask"):
            (tmp / sub).mkdir()
        for i in track(range(n), description=f"{dataset} ({n})", disable=not progress):
            split, frame = render_sample(seed, i, kind, image_size, split_fractions, max_tilt_deg, renderer)
            name = f"{i:06d}.png"
            cv2.imwrite(str(tmp / "images" / name), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR), _PNG_RGB)
            cv2.imwrite(str(tmp / "depth" / name), frame.depth, _PNG)
            cv2.imwrite(str(tmp / "mask" / name), frame.mask, _PNG)
            sample, inst, body = _records(frame, dataset, i, split, kind)
            samples.append(sample)
            instances.extend(inst)
            if body is not None:
                bodies.append(body)
        sam = schema.table_from_records("samples", samples)
        manifest = schema.make_manifest(
            dataset,
            sam,
            image_root=".",
            generator={
                "module": "handkit.data.synth",
                "kind": kind,
                "seed": seed,
                "n": n,
                "image_size": image_size,
                "max_tilt_deg": max_tilt_deg,
                "renderer": renderer,
                "split_fractions": list(map(float, split_fractions)),
            },
            gesture_vocab=GESTURE_VOCAB,
            gestures=list(GESTURE_NAMES),
            mask_labels={"0": "background", "1": "body", "2": "left_hand", "3": "right_hand"},
            depth={
                "encoding": "uint16_mm",
                "background": "random tilted plane 0.2-2 m behind the scene",
                "invalid": 0,
            },
            bbox_convention="tight box of the hand's mask pixels, pixel edges (min - 0.5, max + 0.5) "
            "clipped to [0, W] x [0, H]",
        )
        schema.write_tables(
            tmp,
            manifest,
            sam,
            schema.table_from_records("instances", instances),
            schema.table_from_records("bodies", bodies) if kind == "scenes" else None,
        )
    return Path(out).resolve()
