"""LightningDataModules over the unified format, one per task.

A DataModule points at a dataset folder (``root``). Only the synthetic data configs
(``conf/data/synth_*.yaml``) carry a ``synth`` block: when their folder is absent (or empty),
``prepare_data`` generates the synthetic default data there first and says so, so every experiment
runs on a fresh machine with no download. A folder dataset (``synth: null``) that is missing is an
error naming the path; a folder that exists but is not a dataset is never touched.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
from torch.utils.data import DataLoader, Dataset

from handkit.alignment import normalize_root_relative
from handkit.checks import check_number
from handkit.data.augment import AugmentConfig, apply_pipeline, build_pipeline
from handkit.data.roots import check_dataset_root
from handkit.data.schema import HandDataset, column_array, read_dataset
from handkit.data.seeding import AugmentRNG
from handkit.data.transforms import (
    compose_affines,
    crop_hand,
    hflip_affine,
    mirror_crop,
    square_crop_affine,
    to_tensor_image,
)
from handkit.skeleton import NUM_HAND_JOINTS, REFERENCE_BONES, ROOT_JOINTS, SIDE_SWAP, SIDES


def load_rgb(path: Path) -> np.ndarray:
    """Read an image file as uint8 HxWx3 RGB; raises naming the file when unreadable."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"{path}: cannot read image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


log = logging.getLogger(__name__)


def ensure_dataset(root: str | Path, synth: dict[str, Any] | None) -> Path:
    """Return ``root`` if it holds a dataset. Else, with ``synth`` (a synthetic data config), generate
    one there when the folder is absent or empty; anything else is an error naming the path."""
    root = Path(root)
    if not check_dataset_root(root, synth):
        return root
    from handkit.data.synth import generate_dataset

    log.warning("data.root=%s does not exist yet: generating %s synthetic %s there (data.synth: %s)",
                root, synth.get("n"), synth.get("kind", "crops"), synth)
    generate_dataset(root, **synth)
    return root


class Pose3DDataset(Dataset):
    """Hand crops with their 2D and normalised 3D joints, one item per annotated hand (the task
    encodes the heatmap targets, :mod:`handkit.codecs.heatmap`).

    Item keys: ``image`` (3, S, S) float32; ``kp2d`` (21, 2) crop px after augmentation, NaN where
    not annotated; ``kp2d_valid`` (21,) bool; ``kp3d_norm`` (21, 3) root-relative / scale-bone
    units; ``kp3d_norm_valid`` (21,) bool, joints with a usable 3D target (annotated, and the
    hand's root and scale bone annotated); ``kp3d`` (21, 3) mm, camera frame, NaN where not
    annotated; ``kp3d_valid`` (21,) bool, annotated 3D joints (what metrics score); ``root_mm``
    (3,); ``scale_mm`` (); ``side`` index into skeleton.SIDES (after any flip); for the 2D metrics
    in image px: ``kp2d_image`` (21, 2) the table's 2D joints (image px, NaN where not annotated),
    ``box_image`` (4,) the hand's box (xyxy image px) and ``crop_affine`` (2, 3), image px -> crop px
    of the crop before augmentation, the canonical-side mirror included (exactly the network's input
    geometry where there is no augmentation: the val / test splits).
    Hands need at least ``min_kp3d`` annotated 3D joints (21 for training; 5 fingertips suffice
    to evaluate on Dexter+Object / EgoDexter).

    ``canonical_side="right"`` mirrors every left hand (crop and 3D x) into a right hand before
    augmentation, as FreiHAND-style single-side training does; ``None`` keeps both sides.
    """

    def __init__(
        self,
        ds: HandDataset,
        split: str,
        input_size: int,
        crop_enlarge: float,
        root_joint: str,
        scale_bone: str,
        augment: AugmentConfig | None,
        cache_images: bool,
        canonical_side: str | None,
        min_kp3d: int = NUM_HAND_JOINTS,
    ):
        self.ds = ds
        samples = ds.samples
        inst = ds.instances
        split_of = dict(zip(samples.column("sample_id").to_pylist(), samples.column("split").to_pylist()))
        row_of = {sid: i for i, sid in enumerate(samples.column("sample_id").to_pylist())}
        kp3d_state = column_array(inst, "instances", "kp3d_state")
        sample_ids = inst.column("sample_id").to_pylist()
        has3d = (kp3d_state > 0).sum(axis=1) >= min_kp3d
        keep = np.array([split_of.get(s) == split for s in sample_ids]) & has3d
        self.index = np.flatnonzero(keep)
        if len(self.index) == 0:
            raise ValueError(f"{ds.root}: no hands with >= {min_kp3d} annotated 3D joints in split {split!r}")
        self.sample_rows = np.array([row_of[sample_ids[i]] for i in self.index])
        self.kp2d = column_array(inst, "instances", "kp2d")[self.index]
        self.kp2d_state = column_array(inst, "instances", "kp2d_state")[self.index]
        self.kp3d = column_array(inst, "instances", "kp3d")[self.index]
        self.kp3d_valid = kp3d_state[self.index] > 0
        self.boxes = column_array(inst, "instances", "bbox_xyxy")[self.index]
        self.sides = np.array([SIDES.index(s) for s in np.asarray(inst.column("hand_side").to_pylist())[self.index]])
        self.image_paths = samples.column("image_path").to_pylist()
        self.input_size = input_size
        self.crop_enlarge = crop_enlarge
        self.root_joint = root_joint
        self.scale_bone = scale_bone
        self.canonical_side = canonical_side
        self.pipeline = build_pipeline(augment)
        self.rng = AugmentRNG(self.pipeline)
        self.cache: dict[int, tuple[np.ndarray, np.ndarray]] | None = {} if cache_images else None

    def __len__(self) -> int:
        return len(self.index)

    def _crop(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        if self.cache is not None and i in self.cache:
            return self.cache[i]
        image = load_rgb(self.ds.resolve(self.image_paths[self.sample_rows[i]]))
        crop, kp, _ = crop_hand(image, self.kp2d[i], self.boxes[i], self.input_size, self.crop_enlarge)
        if self.cache is not None:
            self.cache[i] = (crop, kp)
        return crop, kp

    def __getitem__(self, i: int) -> dict[str, Any]:
        crop, kp = self._crop(i)
        kp3d = self.kp3d[i].copy()
        side = SIDES[self.sides[i]]
        affine = square_crop_affine(self.boxes[i], self.input_size, self.crop_enlarge).astype(np.float64)
        if self.canonical_side and side == SIDE_SWAP[self.canonical_side]:
            crop, kp = mirror_crop(crop, kp)
            affine = compose_affines(affine, hflip_affine(self.input_size))
            kp3d[:, 0] *= -1.0
            side = self.canonical_side
        self.rng.generator()  # seeds the pipeline in this process
        out, flipped = apply_pipeline(self.pipeline, crop, kp)
        if flipped:
            kp3d[:, 0] *= -1.0
            side = SIDE_SWAP[side]
        root, bone = ROOT_JOINTS[self.root_joint], REFERENCE_BONES[self.scale_bone]
        kp3d_valid = self.kp3d_valid[i]
        if kp3d_valid[[root, *bone]].all():  # normalised targets need the root and the scale bone
            kp3d_norm, root_mm, scale_mm = normalize_root_relative(kp3d, root, bone)
            kp3d_norm_valid = kp3d_valid
        else:
            kp3d_norm, root_mm, scale_mm = np.zeros_like(kp3d), np.full(3, np.nan), np.full(1, np.nan)
            kp3d_norm_valid = np.zeros(NUM_HAND_JOINTS, bool)
        kp3d_norm = np.where(kp3d_norm_valid[:, None], kp3d_norm, 0.0)
        kp2d = np.asarray(out["keypoints"], np.float32)
        kp2d_valid = (self.kp2d_state[i] > 0) & np.isfinite(kp2d).all(axis=1)
        return {
            "image": to_tensor_image(out["image"]),
            "kp2d": np.where(kp2d_valid[:, None], kp2d, np.nan).astype(np.float32),
            "kp2d_valid": kp2d_valid,
            "kp3d_norm": kp3d_norm.astype(np.float32),
            "kp3d_norm_valid": kp3d_norm_valid,
            "kp3d": kp3d.astype(np.float32),
            "kp3d_valid": kp3d_valid,
            "root_mm": root_mm.reshape(3).astype(np.float32),
            "scale_mm": np.float32(scale_mm.item()),
            "side": SIDES.index(side),
            "kp2d_image": np.where((self.kp2d_state[i] > 0)[:, None], self.kp2d[i], np.nan).astype(np.float32),
            "box_image": np.asarray(self.boxes[i], np.float32),
            "crop_affine": affine.astype(np.float32),
            "index": i,  # the sample's position in the split (handkit.tasks.gather)
        }


STAGE_SPLITS = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",),
                None: ("train", "val", "test")}


@dataclasses.dataclass
class Splits:
    train: str = "train"
    val: str = "val"
    test: str = "test"


class SplitDataModule(L.LightningDataModule):
    """The shared part of the DataModules over one unified-format dataset: ``root`` (generated from
    ``synth`` when it holds no dataset yet), one lazily built dataset per split (``splits`` renames
    them), augmentation on the training split only, and the loaders.

    Subclasses set ``dataset_class`` (called as ``dataset_class(table, split_name, augment=...,
    **item_args)``) and fill ``item_args``.
    """

    dataset_class: type[Dataset]

    def __init__(self, root: str, batch_size: int, num_workers: int, augment: dict[str, float] | None,
                 splits: dict[str, str] | None, synth: dict[str, Any] | None, item_args: dict[str, Any]):
        super().__init__()
        check_number("data.batch_size", batch_size, 1, integer=True)
        check_number("data.num_workers", num_workers, 0, 256, integer=True)
        for key, value in (augment or {}).items():
            check_number(f"data.augment.{key}", value, 0.0, 1.0)
        self.root = Path(root)
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.item_args = item_args
        self.augment = AugmentConfig(**augment) if augment is not None else None  # None: no augmentation
        self.splits = Splits(**(splits or {}))
        self.synth = synth
        self.datasets: dict[str, Dataset] = {}
        self._table: HandDataset | None = None

    def prepare_data(self) -> None:
        ensure_dataset(self.root, self.synth)

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets this stage needs (fit: train + val, validate: val, test: test)."""
        for name in STAGE_SPLITS[stage]:
            self._dataset(name)

    def _dataset(self, name: str) -> Dataset:
        if name not in self.datasets:
            if self._table is None:
                self._table = read_dataset(ensure_dataset(self.root, self.synth))
            self.datasets[name] = self.dataset_class(
                self._table, getattr(self.splits, name), augment=self.augment if name == "train" else None,
                **self.item_args,
            )
        return self.datasets[name]

    def _loader(self, name: str, shuffle: bool) -> DataLoader:
        return DataLoader(
            self.datasets[name],
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            drop_last=shuffle and len(self.datasets[name]) > self.batch_size,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)


class Pose3DDataModule(SplitDataModule):
    """3D hand pose from RGB crops (SPEC §4) over any unified-format dataset with kp3d."""

    dataset_class = Pose3DDataset

    def __init__(
        self,
        root: str,
        batch_size: int = 8,
        num_workers: int = 0,
        input_size: int = 256,
        crop_enlarge: float = 1.3,
        root_joint: str = "middle_mcp",
        scale_bone: str = "middle_mcp_pip",
        augment: dict[str, float] | None = None,
        splits: dict[str, str] | None = None,
        cache_images: bool = False,
        canonical_side: str | None = "right",
        min_kp3d: int = NUM_HAND_JOINTS,
        synth: dict[str, Any] | None = None,
    ):
        check_number("data.input_size", input_size, 16, 4096, integer=True)
        check_number("data.crop_enlarge", crop_enlarge, 0.0, 10.0, lo_open=True)
        check_number("data.min_kp3d", min_kp3d, 1, NUM_HAND_JOINTS, integer=True)
        super().__init__(root, batch_size, num_workers, augment, splits, synth, item_args={
            "input_size": input_size, "crop_enlarge": crop_enlarge, "root_joint": root_joint, "scale_bone": scale_bone,
            "cache_images": cache_images, "canonical_side": canonical_side, "min_kp3d": min_kp3d,
        })

    def mean_pose(self) -> np.ndarray:
        """(21, 3) mean normalised training pose: the "mean pose" reference predictor."""
        tr = self._dataset("train")
        a = self.item_args
        kp3d = tr.kp3d.copy()
        if tr.canonical_side:
            kp3d[tr.sides == SIDES.index(SIDE_SWAP[tr.canonical_side]), :, 0] *= -1.0
        normed, _, _ = normalize_root_relative(kp3d, ROOT_JOINTS[a["root_joint"]], REFERENCE_BONES[a["scale_bone"]])
        return normed.mean(axis=0)
