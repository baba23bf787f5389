"""Hand detection data: whole images with hand boxes, sides and upper-body keypoints (SPEC §2–3).

Each image is fitted into an ``input_size``² square by one 2x3 affine (letterbox; at training time
also a random zoom / shift and a horizontal mirror, drawn with ``torch.rand`` so DataLoader workers
and ``torch.manual_seed`` control it), applied to RGB (bilinear), depth (nearest, so invalid 0 never
blends into valid readings), boxes (extent of the warped corners) and body keypoints by the same
matrix, which the item returns as ``affine``. Photometric augmentation (albumentations colour
jitter, noise, blur: :func:`handkit.data.augment.build_photometric_pipeline`) acts on the RGB before the
RGB-D fusion of :mod:`handkit.data.fusion`; then ImageNet normalisation.

A mirror makes a left hand look like a right one: sides swap (unknown stays unknown) and the body
keypoints are re-indexed by ``skeleton.BODY_FLIP_PERM``.

Item / batch contract (``M = max_hands``; hand slots are padded; input px are pixels of the
``input_size``² image, pixel centres at integer coordinates):

- ``image`` (3, S, S) float32
- ``boxes`` (M, 4) float32 xyxy input px, clipped to [-0.5, S - 0.5] (the image's extent); 0 in pads
- ``labels`` (M,) int64 class index where ``valid``: ``classes="hand"``: 0; ``classes="sides"``:
  0 left, 1 right, -1 for a hand of unknown side (no class target); -1 where not ``valid``
- ``sides`` (M,) int64 0 left, 1 right, -1 unknown or pad
- ``valid`` (M,) bool: a real hand whose clipped box has positive area (unknown sides included)
- ``body_kp`` (10, 2) float32 input px (0 where not visible); ``body_vis`` (10,) bool: annotated
  (kp2d_state > 0) and inside the image; all False when the sample has no body
- ``affine`` (2, 3) float32 original image px -> input px
- ``image_id`` () int64, the sample's row in the samples table
- ``gt_boxes_orig`` (M, 4) float32 xyxy original image px of every real hand; 0 in pads
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from handkit.checks import check_number
from handkit.data.augment import AugmentConfig, build_photometric_pipeline
from handkit.data.datamodule import SplitDataModule, load_rgb
from handkit.data.depth import load_depth_mm
from handkit.data.fusion import RGBDFusion
from handkit.data.schema import HandDataset, column_array
from handkit.data.seeding import AugmentRNG
from handkit.data.transforms import (
    compose_affines,
    hflip_affine,
    letterbox_affine,
    to_tensor_image,
    warp_boxes,
    warp_points,
    warp_rgbd,
    zoom_shift_affine,
)
from handkit.skeleton import BODY_FLIP_PERM, BODY_FORMAT, NUM_BODY_KEYPOINTS, SIDES

CLASS_SETUPS = ("hand", "sides")
_SIDE_CODE = {"left": 0, "right": 1, "unknown": -1}


def _side_codes(ds: HandDataset) -> np.ndarray:
    """(N_instances,) int64 0 left / 1 right / -1 unknown from instances.hand_side."""
    names = ds.instances.column("hand_side").to_pylist()
    bad = sorted(set(names) - set(SIDES))
    if bad:
        raise ValueError(f"{ds.root}: instances.hand_side has values {bad}, expected one of {SIDES}")
    return np.array([_SIDE_CODE[s] for s in names], np.int64)


def _body_keypoints(ds: HandDataset) -> tuple[np.ndarray, np.ndarray]:
    """Per sample row: (N, 10, 2) body kp2d px (NaN without a body) and (N, 10) annotated mask."""
    n = ds.samples.num_rows
    kp = np.full((n, NUM_BODY_KEYPOINTS, 2), np.nan, np.float64)
    vis = np.zeros((n, NUM_BODY_KEYPOINTS), bool)
    if ds.bodies is None or ds.bodies.num_rows == 0:
        return kp, vis
    seen = np.zeros(n, bool)
    row_of = {sid: i for i, sid in enumerate(ds.samples.column("sample_id").to_pylist())}
    b = ds.bodies
    sample_ids = b.column("sample_id").to_pylist()
    for sid, fmt, pts, state in zip(
        sample_ids,
        b.column("format").to_pylist(),
        b.column("kp2d").to_pylist(),
        b.column("kp2d_state").to_pylist(),
    ):
        pts = np.asarray(pts, np.float64).reshape(-1, 2)  # stored flat, row-major
        if fmt != BODY_FORMAT or len(pts) != NUM_BODY_KEYPOINTS or len(state) != NUM_BODY_KEYPOINTS:
            raise ValueError(
                f"{ds.root}: bodies row of {sid!r} has format {fmt!r} with {len(pts)} kp2d points; "
                f"detection needs {BODY_FORMAT} ({NUM_BODY_KEYPOINTS})"
            )
        if sid not in row_of:
            raise ValueError(f"{ds.root}: bodies.sample_id {sid!r} is not in the samples table")
        r = row_of[sid]
        if seen[r]:
            raise ValueError(f"{ds.root}: sample {sid!r} has several bodies; detection uses one per image")
        seen[r] = True
        kp[r] = pts
        vis[r] = np.asarray(state) > 0
    return kp, vis


class DetectionDataset(Dataset):
    """Images of one split with their hands (all of them, any side), see the module docstring."""

    def __init__(
        self,
        ds: HandDataset,
        split: str,
        input_size: int,
        fusion: RGBDFusion,
        classes: str,
        max_hands: int,
        augment: AugmentConfig | None,
    ):
        if classes not in CLASS_SETUPS:
            raise ValueError(f"detection classes must be one of {CLASS_SETUPS}, got {classes!r}")
        self.ds = ds
        samples = ds.samples
        sample_ids = samples.column("sample_id").to_pylist()
        self.rows = np.flatnonzero(np.asarray(samples.column("split").to_pylist()) == split)
        if len(self.rows) == 0:
            raise ValueError(f"{ds.root}: no samples in split {split!r}")
        row_of = {sid: i for i, sid in enumerate(sample_ids)}
        inst_sids = ds.instances.column("sample_id").to_pylist()
        missing = sorted(set(inst_sids) - set(row_of))
        if missing:
            raise ValueError(f"{ds.root}: instances.sample_id {missing[:3]} not in the samples table")
        inst_rows = np.array([row_of[s] for s in inst_sids], np.int64)
        order = np.argsort(inst_rows, kind="stable")
        counts = np.bincount(inst_rows, minlength=len(sample_ids))
        over = self.rows[counts[self.rows] > max_hands]
        if len(over):
            raise ValueError(
                f"{ds.root}: sample {sample_ids[over[0]]!r} has {counts[over[0]]} hands, more than max_hands={max_hands}"
            )
        # the hands of sample row r are rows first[r] .. first[r + 1] - 1 of the sorted arrays below
        self.first = np.concatenate([[0], np.cumsum(counts)])
        self.boxes = column_array(ds.instances, "instances", "bbox_xyxy")[order].astype(np.float64)
        self.sides = _side_codes(ds)[order]
        self.body_kp, self.body_vis = _body_keypoints(ds)
        self.image_paths = samples.column("image_path").to_pylist()
        self.depth_paths = samples.column("depth_path").to_pylist()
        self.depth_encodings = samples.column("depth_encoding").to_pylist()
        self.sample_ids = sample_ids
        self.input_size = input_size
        self.fusion = fusion
        self.classes = classes
        self.max_hands = max_hands
        self.augment = augment
        self.photometric = build_photometric_pipeline(augment) if augment is not None else None
        self.rng = AugmentRNG(self.photometric)

    def __len__(self) -> int:
        return len(self.rows)

    def _load(self, r: int) -> tuple[np.ndarray, np.ndarray | None]:
        rgb = load_rgb(self.ds.resolve(self.image_paths[r]))
        if not self.fusion.needs_depth:
            return rgb, None
        if self.depth_paths[r] is None:
            raise ValueError(
                f"sample {self.sample_ids[r]!r}: fusion {self.fusion.mode!r} needs samples.depth_path"
            )
        path = self.ds.resolve(self.depth_paths[r])
        depth = load_depth_mm(path, self.depth_encodings[r])
        if depth is None:
            raise FileNotFoundError(f"{path}: cannot read depth image of sample {self.sample_ids[r]!r}")
        if depth.shape != rgb.shape[:2]:
            raise ValueError(
                f"sample {self.sample_ids[r]!r}: depth {depth.shape} and image {rgb.shape[:2]} differ; "
                "detection fusion needs depth registered to the colour image"
            )
        return rgb, depth

    def _affine(self, width: int, height: int) -> tuple[np.ndarray, bool]:
        """Original px -> input px, and whether it mirrors."""
        size = self.input_size
        affine = letterbox_affine(width, height, size)
        a = self.augment
        if a is None:
            return affine, False
        u = torch.rand(4, dtype=torch.float64).numpy()
        zoom = zoom_shift_affine(
            size,
            1 + a.scale * (2 * u[0] - 1),
            a.shift * size * (2 * u[1] - 1),
            a.shift * size * (2 * u[2] - 1),
        )
        affine = compose_affines(affine, zoom)
        flipped = bool(u[3] < a.hflip)
        return (compose_affines(affine, hflip_affine(size)) if flipped else affine), flipped

    def __getitem__(self, i: int) -> dict[str, Any]:
        r = int(self.rows[i])
        size, m = self.input_size, self.max_hands
        rgb, depth = self._load(r)
        affine, flipped = self._affine(rgb.shape[1], rgb.shape[0])
        image, depth = warp_rgbd(rgb, depth, affine, size)
        if self.photometric is not None:
            self.rng.generator()  # seeds the pipeline in this process
            image = self.photometric(image=image)["image"]
        image = self.fusion(image, depth)

        lo, hi = self.first[r], self.first[r + 1]
        n = hi - lo
        orig = self.boxes[lo:hi]
        boxes = np.clip(warp_boxes(affine, orig), -0.5, size - 0.5)
        sides = self.sides[lo:hi].copy()
        if flipped:
            sides = np.where(sides >= 0, 1 - sides, -1)
        out_boxes = np.zeros((m, 4), np.float32)
        out_orig = np.zeros((m, 4), np.float32)
        out_sides = np.full(m, -1, np.int64)
        valid = np.zeros(m, bool)
        out_boxes[:n], out_orig[:n], out_sides[:n] = boxes, orig, sides
        valid[:n] = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        labels = np.where(valid, 0 if self.classes == "hand" else out_sides, -1)

        body_kp = warp_points(affine, self.body_kp[r])
        body_vis = self.body_vis[r].copy()
        if flipped:
            body_kp, body_vis = body_kp[list(BODY_FLIP_PERM)], body_vis[list(BODY_FLIP_PERM)]
        body_vis &= np.isfinite(body_kp).all(axis=1) & ((body_kp >= -0.5) & (body_kp <= size - 0.5)).all(
            axis=1
        )
        return {
            "image": torch.from_numpy(to_tensor_image(image)),
            "boxes": torch.from_numpy(out_boxes),
            "labels": torch.from_numpy(labels.astype(np.int64)),
            "sides": torch.from_numpy(out_sides),
            "valid": torch.from_numpy(valid),
            "body_kp": torch.from_numpy(np.where(body_vis[:, None], body_kp, 0.0).astype(np.float32)),
            "body_vis": torch.from_numpy(body_vis),
            "affine": torch.from_numpy(affine.astype(np.float32)),
            "image_id": torch.tensor(r, dtype=torch.int64),
            "gt_boxes_orig": torch.from_numpy(out_orig),
            "index": i,  # the sample's position in the split (handkit.tasks.gather)
        }


class DetectionDataModule(SplitDataModule):
    """Hand detection (SPEC §2) over any unified-format dataset with hand boxes, with the RGB-D
    fusion variant ``fusion`` (SPEC §3), depth working range [d_min, d_max] mm and invalid-depth
    policy ``invalid_depth``; ``classes`` "hand" (one class) or "sides" (left / right).

    ``synth``: keyword arguments of :func:`handkit.data.synth.generate_dataset` used when ``root``
    holds no dataset yet (``kind`` defaults to "scenes").
    """

    dataset_class = DetectionDataset

    def __init__(
        self,
        root: str,
        batch_size: int = 32,
        num_workers: int = 0,
        input_size: int = 512,
        fusion: str = "rgb",
        d_min: float = 400.0,
        d_max: float = 2000.0,
        invalid_depth: str = "far",
        classes: str = "hand",
        max_hands: int = 32,
        augment: dict[str, float] | None = None,
        splits: dict[str, str] | None = None,
        synth: dict[str, Any] | None = None,
    ):
        if classes not in CLASS_SETUPS:
            raise ValueError(f"detection classes must be one of {CLASS_SETUPS}, got {classes!r}")
        check_number("data.max_hands", max_hands, 1, 1000, integer=True)
        check_number("data.input_size", input_size, 8, 4096, integer=True)
        check_number("data.d_min", d_min, 0.0)
        check_number("data.d_max", d_max, d_min, lo_open=True)
        super().__init__(
            root, batch_size, num_workers, augment, splits,
            synth={"kind": "scenes", **synth} if synth else None,  # scenes: bodies + two hands
            item_args={"input_size": input_size, "fusion": RGBDFusion(fusion, d_min, d_max, invalid_depth),
                       "classes": classes, "max_hands": max_hands},
        )

    @property
    def num_classes(self) -> int:
        return 1 if self.item_args["classes"] == "hand" else 2
