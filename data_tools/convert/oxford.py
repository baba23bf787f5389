"""Oxford Hands (Mittal, Zisserman & Torr, BMVC 2011) -> unified format.

Layout: ``hand_dataset/{training_dataset/training_data, validation_dataset/validation_data,
test_dataset/test_data}/{images/<stem>.jpg, annotations/<stem>.mat}`` -> splits train / val / test.
``src`` may be the folder holding ``hand_dataset/`` or ``hand_dataset`` itself (detected). Some
copies reportedly name the annotation folder ``new_annotations`` (unverified): ``annotations`` is
used when present, else ``new_annotations``; the manifest records which.

Annotation ``.mat``: ``boxes`` is a 1xN cell; ``boxes[0][k][0, 0]`` is a struct with fields ``a, b,
c, d``, each a 1x2 ``[y, x]`` corner (Matlab 1-based px) of a rotated rectangle, and in the current
release a 5th field holding ``'L'`` / ``'R'``. Its name is not documented, so the fields are read
from ``dtype.names``: any field other than a-d is the side field (side_source "annotation"); without
one, or when it is empty, the side is ``unknown`` (side_source "none").

Per hand: ``obb`` = the 4 corners as 0-based ``(x, y)`` (``[y, x] -> (x - 1, y - 1)``) in source
order (which edge is the wrist edge is unverified, so the order is kept as given); ``bbox_xyxy`` =
min/max over the corners (``obb_extent``), clipped to [0, W] x [0, H] when it is at most 1 px
outside, else ConversionError; ``is_difficult`` = axis-aligned area of the unclipped extent
<= 1500 px^2 (the evaluation counts only "bigger" hands).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import scipy.io

from data_tools.convert import register_converter
from data_tools.convert.base import (
    ConversionError,
    Converter,
    Record,
    check_box_inside,
    check_finite,
    image_size,
)

SPLIT_DIRS = {"train": "training_dataset/training_data", "val": "validation_dataset/validation_data",
              "test": "test_dataset/test_data"}
ANNOTATION_DIRS = ("annotations", "new_annotations")
CORNERS = ("a", "b", "c", "d")
SIDES = {"L": "left", "R": "right"}
BIG_HAND_AREA_PX2 = 1500.0


def _root(src: Path) -> Path:
    """The ``hand_dataset`` folder: ``src`` itself or its child of that name."""
    return src / "hand_dataset" if (src / "hand_dataset").is_dir() else src


@register_converter
class Oxford(Converter):
    name = "oxford"
    dataset = "oxford"
    version = "1"
    splits = ("train", "val", "test")
    summary = "Oxford Hands (BMVC 2011): rotated hand boxes with L / R sides"
    source = "https://www.robots.ox.ac.uk/~vgg/data/hands/ : hand_dataset.tar.gz"
    layout = """\
<src>/hand_dataset/                     (or --src is hand_dataset/ itself)
  training_dataset/training_data/       -> split train
    annotations/<stem>.mat              'boxes': per hand the corners a, b, c, d ([y, x], 1-based) and L / R
    images/<stem>.jpg                   the image of each annotation file (its header gives the size)
  validation_dataset/validation_data/   -> split val   (annotations/, images/ as above)
  test_dataset/test_data/               -> split test  (annotations/, images/ as above)
(annotations/ may be named new_annotations/ in some copies)
"""

    def _annotation_dir(self, src: Path, split: str) -> Path | None:
        base = _root(src) / SPLIT_DIRS[split]
        return next((base / d for d in ANNOTATION_DIRS if (base / d).is_dir()), None)

    def available_splits(self, src: Path) -> list[str]:
        return [s for s in self.splits if self._annotation_dir(src, s) is not None]

    def missing_source(self, src: Path, splits) -> str | None:
        is_root = _root(src) == src and any((src / d.split("/")[0]).is_dir() for d in SPLIT_DIRS.values())
        prefix = "" if is_root else "hand_dataset/"
        for split in splits or self.available_splits(src) or ["train"]:
            base = f"{prefix}{SPLIT_DIRS[split]}/"
            if self._annotation_dir(src, split) is None:
                return f"{base}annotations/"
            if not (src / base / "images").is_dir():
                return f"{base}images/"
        return None

    def annotation_files(self, src: Path) -> list[Path]:
        listing = self._listing(src, self.available_splits(src))
        return [src / folder / f"{stem}.mat" for folder, stem in listing]

    def _listing(self, src: Path, splits) -> list[tuple[str, str]]:
        """(annotation folder relative to src, stem) per annotation file, sorted by name within a split."""
        out = []
        for split in splits:
            folder = self._annotation_dir(src, split)
            if folder is None:
                base = _root(src) / SPLIT_DIRS[split]
                raise FileNotFoundError(f"{base}: no annotations folder for split {split}")
            rel = str(folder.relative_to(src))
            out += [(rel, p.stem) for p in sorted(folder.glob("*.mat"))]
        return out

    def items(self, src: Path, splits) -> list[list[str]]:
        return [[split, stem] for split in splits for _, stem in self._listing(src, [split])]

    def _hand(self, box: Any, width: int, height: int, file: Path, rec: str) -> dict[str, Any]:
        """One cell entry (1x1 struct) -> obb (4, 2), bbox, is_difficult, side; ``rec`` names the cell."""
        struct = np.asarray(box).reshape(-1)
        names = struct.dtype.names or ()
        if struct.size != 1 or not set(CORNERS) <= set(names):
            raise ConversionError(file, rec, "boxes", f"not a 1x1 struct with fields a-d (fields {names})")
        struct = struct[0]
        corners = []
        for c in CORNERS:
            yx = np.asarray(struct[c], dtype=object).reshape(-1)
            if yx.size != 2:
                raise ConversionError(file, rec, c, f"{yx.size} values, expected [y, x]")
            corners.append(check_finite(yx, file, rec, c)[::-1] - 1.0)
        obb = np.array(corners)
        lo, hi = obb.min(0), obb.max(0)
        check_box_inside(np.concatenate([lo, hi]), width, height, file, rec)
        side, side_source = "unknown", "none"
        for name in names:
            if name in CORNERS:
                continue
            value = np.asarray(struct[name]).reshape(-1)
            if value.size == 0:
                continue
            letter = str(value[0]).strip().upper()
            if letter not in SIDES:
                raise ConversionError(file, rec, name, f"side {value[0]!r} is not 'L' or 'R'")
            side, side_source = SIDES[letter], "annotation"
        return {"hand_side": side, "side_source": side_source, "bbox_source": "obb_extent", "obb": obb,
                "bbox_xyxy": np.clip(np.concatenate([lo, hi]), 0, [width, height, width, height]),
                "is_difficult": bool(np.prod(hi - lo) <= BIG_HAND_AREA_PX2)}

    def convert(self, src: Path, item: list[str]) -> Record:
        split, stem = item
        folder = self._annotation_dir(src, split)
        file = folder / f"{stem}.mat"
        rec = stem
        image_path = f"{(_root(src) / SPLIT_DIRS[split] / 'images').relative_to(src)}/{stem}.jpg"
        width, height = image_size(src / image_path, rec)
        # a damaged .mat makes scipy raise many types (TypeError, ZeroDivisionError, MemoryError, ...)
        try:
            boxes = scipy.io.loadmat(file)["boxes"]
        except Exception as e:
            raise ConversionError(file, rec, "boxes", f"unreadable annotation ({e!r})") from e
        sid = f"oxford/{split}/{stem}"
        hands = [{"sample_id": sid, "instance_id": k,
                  **self._hand(box, width, height, file, f"{rec}/boxes{{{k + 1}}}")}
                 for k, box in enumerate(boxes.reshape(-1))]
        sample = {
            "sample_id": sid, "dataset": self.dataset, "split": split, "image_path": image_path,
            "image_width": width, "image_height": height,
        }
        return Record(sample, hands)

    def manifest_extra(self, src: Path) -> dict[str, Any]:
        folders = {s: self._annotation_dir(src, s).name for s in self.available_splits(src)}
        return {
            "pixel_convention": "Matlab 1-based [y, x] corners converted to 0-based (x - 1, y - 1)",
            "bbox_rule": "min/max over the 4 obb corners, clipped to [0, W] x [0, H] (at most 1 px outside)",
            "is_difficult_rule": f"axis-aligned area of the corner extent <= {BIG_HAND_AREA_PX2:g} px^2",
            "annotation_folders": folders,
        }
