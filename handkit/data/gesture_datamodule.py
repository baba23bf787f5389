"""Gesture classification data (paper B, SPEC §5): one RGB-D gesture crop per labelled hand.

A hand is an item when its gesture is in the class set (``data.classes``,
:data:`handkit.hand.gestures.CLASS_SETS`): per-hand labels (the ``instances.gesture`` column, with
the hand's box), else the image-level ``samples.gesture`` with the sample's only box, or the whole
image when the sample has no box (pre-cropped sets such as fingerspelling5). Labels outside the
class set are left out and counted. The crop is :func:`handkit.data.gesture_crop.gesture_crop`,
the same step inference runs.

Splits: the dataset's ``split`` column, or by subject (``subject_split``: the samples'
``sequence`` is the subject, as fingerspelling5 writes it): ``test`` lists the held-out subjects
(leave-one-subject-out: one subject), ``val`` the validation subjects, or null to hold out a
deterministic ``val_fraction`` of the training subjects' frames (hashed sample ids).
"""

from __future__ import annotations

import hashlib
import logging
from collections import Counter
from typing import Any

import cv2
import numpy as np
from torch.utils.data import Dataset

from handkit.checks import check_number
from handkit.data.augment import AugmentConfig, build_photometric_pipeline
from handkit.data.datamodule import SplitDataModule, load_rgb
from handkit.data.depth import load_depth_mm
from handkit.data.gesture_crop import depth_input, gesture_crop
from handkit.data.schema import HandDataset, column_array
from handkit.data.seeding import AugmentRNG
from handkit.data.transforms import to_tensor_image
from handkit.hand.gestures import ClassSet, class_set

log = logging.getLogger(__name__)


def _val_hash(sample_id: str) -> float:
    """A stable number in [0, 1) per sample id (the same on every machine and run)."""
    return int.from_bytes(hashlib.blake2b(sample_id.encode(), digest_size=8).digest(), "big") / 2**64


def sample_splits(ds: HandDataset, subject_split: dict[str, Any] | None, val_fraction: float) -> list[str]:
    """The split of each sample row: the ``split`` column, or by subject (see the module doc)."""
    if subject_split is None:
        return ds.samples.column("split").to_pylist()
    subjects = ds.samples.column("sequence").to_pylist()
    known = sorted({s for s in subjects if s is not None})
    test, val = list(subject_split.get("test") or []), subject_split.get("val")
    for key, chosen in (("test", test), ("val", val or [])):
        missing = sorted(set(map(str, chosen)) - set(known))
        if missing:
            raise ValueError(f"{ds.root}: data.subject_split.{key} names subjects {missing} that the dataset does "
                             f"not have (its samples' sequence column holds {known})")
    if not test:
        raise ValueError("data.subject_split.test must name at least one held-out subject")
    out = []
    for sid, subject in zip(ds.samples.column("sample_id").to_pylist(), subjects):
        if subject in test:
            out.append("test")
        elif val is not None:
            out.append("val" if subject in val else "train")
        else:
            out.append("val" if _val_hash(sid) < val_fraction else "train")
    return out


class GestureDataset(Dataset):
    """Gesture crops of one split.

    Item keys: ``rgb`` (3, S, S) float32 ImageNet-normalised, background (outside the depth gate)
    black; ``depth`` (1, S, S) float32, the hand's depth relative to its median over half the gate
    (:func:`handkit.data.gesture_crop.depth_input`), 0 off the hand; ``has_depth`` bool;
    ``label`` int64 index into the class set; ``subject`` str (the sample's sequence, "" if none).

    Training augmentation (``augment``): the box is scaled by U(1 ± scale) and shifted by
    U(± shift) of its size before cropping, the crops are mirrored with probability ``hflip``
    (a static gesture keeps its label on the other hand), and the RGB crop gets the photometric
    transforms (colour jitter, noise, blur).
    """

    def __init__(self, ds: HandDataset, split: str, classes: ClassSet, input_size: int, margin_px: float,
                 gate_mm: float, cache_images: bool, subject_split: dict[str, Any] | None = None,
                 val_fraction: float = 0.1, augment: AugmentConfig | None = None):
        self.ds, self.classes = ds, classes
        split_of = sample_splits(ds, subject_split, val_fraction)
        vocab = ds.samples.column("gesture_vocab").to_pylist() if "gesture_vocab" in ds.samples.column_names else []
        bad = sorted({v for v in vocab if v is not None and v not in classes.vocabularies})
        if bad:
            raise ValueError(f"{ds.root}: gesture vocabulary {bad} is not one of class set {classes.name!r}'s "
                             f"{list(classes.vocabularies)}; choose data.classes for this dataset")
        items, skipped = self._items(split_of, split)
        if skipped:
            log.warning("%s split %s: left out %d hands whose gesture is not in class set %r: %s", ds.root, split,
                        sum(skipped.values()), classes.name, dict(sorted(skipped.items())))
        if not items:
            raise ValueError(f"{ds.root}: no hands labelled with a gesture of class set {classes.name!r} in split "
                             f"{split!r}")
        self.rows = np.array([r for r, _, _ in items])
        self.boxes = np.array([b for _, b, _ in items], np.float64).reshape(-1, 4)
        self.labels = np.array([classes.index(g) for _, _, g in items], np.int64)
        self.skipped = dict(skipped)
        sam = ds.samples
        self.image_paths = sam.column("image_path").to_pylist()
        self.depth_paths = sam.column("depth_path").to_pylist()
        self.depth_encodings = sam.column("depth_encoding").to_pylist()
        self.subjects = [s or "" for s in sam.column("sequence").to_pylist()]
        self.input_size, self.margin_px, self.gate_mm = input_size, margin_px, gate_mm
        self.augment = augment
        self.photometric = build_photometric_pipeline(augment) if augment is not None else None
        self.rng = AugmentRNG(self.photometric)
        self.cache: dict[int, tuple[np.ndarray, np.ndarray | None]] | None = {} if cache_images else None

    def _items(self, split_of: list[str], split: str) -> tuple[list[tuple[int, np.ndarray, str]], Counter]:
        sam, inst = self.ds.samples, self.ds.instances
        row_of = {sid: i for i, sid in enumerate(sam.column("sample_id").to_pylist())}
        inst_rows = [row_of[s] for s in inst.column("sample_id").to_pylist()]
        inst_gesture = inst.column("gesture").to_pylist()
        boxes = column_array(inst, "instances", "bbox_xyxy")
        by_row: dict[int, list[int]] = {}
        for k, r in enumerate(inst_rows):
            by_row.setdefault(r, []).append(k)
        widths, heights = sam.column("image_width").to_pylist(), sam.column("image_height").to_pylist()
        items, skipped = [], Counter()
        for r, (image_gesture, w, h) in enumerate(zip(sam.column("gesture").to_pylist(), widths, heights)):
            if split_of[r] != split:
                continue
            hands = [(boxes[k], inst_gesture[k]) for k in by_row.get(r, []) if inst_gesture[k] is not None]
            if not hands and image_gesture is not None:
                boxed = [boxes[k] for k in by_row.get(r, []) if np.isfinite(boxes[k]).all()]
                box = boxed[0] if len(boxed) == 1 else np.array([0.0, 0.0, w, h])
                hands = [(box, image_gesture)]
            for box, gesture in hands:
                if gesture not in self.classes.labels:
                    skipped[gesture] += 1
                elif np.isfinite(box).all():
                    items.append((r, np.asarray(box, np.float64), gesture))
        return items, skipped

    def __len__(self) -> int:
        return len(self.labels)

    def _images(self, row: int) -> tuple[np.ndarray, np.ndarray | None]:
        if self.cache is not None and row in self.cache:
            return self.cache[row]
        rgb = load_rgb(self.ds.resolve(self.image_paths[row]))
        depth = None
        if self.depth_paths[row]:
            path = self.ds.resolve(self.depth_paths[row])
            depth = load_depth_mm(path, self.depth_encodings[row])
            if depth is None:
                raise FileNotFoundError(f"{path}: cannot read depth image (samples.depth_path of row {row})")
            if depth.shape != rgb.shape[:2]:  # registered but stored at another resolution
                depth = cv2.resize(depth, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_NEAREST)
            depth = depth.astype(np.float32)
        if self.cache is not None:
            self.cache[row] = (rgb, depth)
        return rgb, depth

    def _jitter(self, box: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        a = self.augment
        if a is None or (a.scale <= 0 and a.shift <= 0):
            return box
        c, half = (box[:2] + box[2:]) / 2, (box[2:] - box[:2]) / 2
        half = half * rng.uniform(1 - a.scale, 1 + a.scale)
        c = c + rng.uniform(-a.shift, a.shift, 2) * 2 * half
        return np.concatenate([c - half, c + half])

    def __getitem__(self, i: int) -> dict[str, Any]:
        row = int(self.rows[i])
        rgb, depth = self._images(row)
        h, w = rgb.shape[:2]
        rng = self.rng.generator()  # also seeds the photometric pipeline in this process
        box = self._jitter(self.boxes[i], rng)
        box = np.clip(box, 0, [w, h, w, h]) if (box[2] > 0 and box[3] > 0 and box[0] < w and box[1] < h) else self.boxes[i]
        crop = gesture_crop(rgb, depth, box, self.input_size, self.margin_px, self.gate_mm)
        rgb_crop, d = crop.rgb, depth_input(crop, self.gate_mm)
        if self.augment is not None:
            if self.augment.hflip > 0 and rng.random() < self.augment.hflip:
                rgb_crop, d = np.ascontiguousarray(rgb_crop[:, ::-1]), np.ascontiguousarray(d[:, :, ::-1])
            rgb_crop = self.photometric(image=rgb_crop)["image"]
        return {"rgb": to_tensor_image(rgb_crop), "depth": d, "has_depth": depth is not None,
                "label": self.labels[i], "subject": self.subjects[row],
                "index": i}  # the sample's position in the split (handkit.tasks.gather)


class GestureDataModule(SplitDataModule):
    """Static hand-gesture classification (paper B, SPEC §5) over any unified-format dataset with
    gesture labels; see the module doc for items and splits."""

    dataset_class = GestureDataset

    def __init__(self, root: str, classes: str, batch_size: int = 32, num_workers: int = 0, input_size: int = 112,
                 margin_px: float = 5.0, gate_mm: float = 200.0, subject_split: dict[str, Any] | None = None,
                 val_fraction: float = 0.1, augment: dict[str, float] | None = None,
                 splits: dict[str, str] | None = None, cache_images: bool = False,
                 synth: dict[str, Any] | None = None):
        check_number("data.input_size", input_size, 32, 4096, integer=True)
        check_number("data.margin_px", margin_px, 0.0, 1000.0)
        check_number("data.gate_mm", gate_mm, 0.0, 10000.0, lo_open=True)
        check_number("data.val_fraction", val_fraction, 0.0, 1.0)
        self.class_set = class_set(classes)
        super().__init__(root, batch_size, num_workers, augment, splits, synth, item_args={
            "classes": self.class_set, "input_size": input_size, "margin_px": margin_px, "gate_mm": gate_mm,
            "cache_images": cache_images, "subject_split": subject_split, "val_fraction": val_fraction,
        })
