"""Shared reading of the Dexter+Object and EgoDexter fingertip annotations (5 tips per frame).

Text format (both datasets): one line per frame; entries separated by ``;``, coordinates by ``,``
(spaces allowed); the first 5 entries are the tips thumb, index, middle, ring, little (more entries
may follow and are ignored). Blank lines are skipped, as the reference reader (Minimal-Hand-pytorch,
``pandas.read_table``) does; line ``i`` belongs to the ``i``-th frame of the sorted image listing.
Tips fill canonical joints 4, 8, 12, 16, 20; all other joints have state 0. Annotated tips have
state 3 (visibility unknown), missing ones state 0.

Hand box (``keypoint_extent``): the extent of the valid projected tips grown on every side by
``max(BOX_MARGIN_MIN_PX, BOX_MARGIN_FRAC * longer side)`` and clipped to the image -- an approximate
hand box, since the tips alone do not cover the palm.
"""

from __future__ import annotations

import abc
import os
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from data_tools.convert.base import ConversionError, Converter, first_missing
from handkit.data.schema import STATE_UNKNOWN_VISIBILITY
from handkit.skeleton import FINGER_TIPS, NUM_HAND_JOINTS

NUM_TIPS = 5
IMAGE_SUFFIXES = (".png", ".bmp", ".jpg", ".jpeg")
BOX_MARGIN_FRAC = 0.25
BOX_MARGIN_MIN_PX = 20.0
BOX_RULE = (f"extent of the valid projected fingertips grown by max({BOX_MARGIN_MIN_PX:g} px, "
            f"{BOX_MARGIN_FRAC:g} x longer side) on every side, clipped to the image")


def read_lines(path: Path, field: str = "text") -> list[str]:
    """The non-blank lines of an annotation text file (FileNotFoundError naming it when absent;
    ConversionError naming it and ``field`` when unreadable or not UTF-8 text)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing fingertip annotation file")
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as e:
        raise ConversionError(path, "-", field, f"unreadable file ({e})") from e
    except UnicodeDecodeError as e:
        raise ConversionError(path, "-", field, f"not UTF-8 text (invalid byte at offset {e.start})") from e
    return [line for line in text.splitlines() if line.strip()]


def parse_tips(line: str, dim: int, file: str | os.PathLike, record: str, field: str) -> np.ndarray:
    """First 5 ``;``-entries of ``line`` as (5, dim) float64; an empty coordinate becomes NaN,
    a written NaN / inf is a ConversionError."""
    entries = line.split(";")
    if len(entries) < NUM_TIPS:
        raise ConversionError(file, record, field, f"{len(entries)} entries, expected >= {NUM_TIPS} fingertips")
    out = np.full((NUM_TIPS, dim), np.nan)
    for k, entry in enumerate(entries[:NUM_TIPS]):
        coords = entry.split(",")
        if len(coords) != dim:
            raise ConversionError(file, record, field, f"tip {k}: {len(coords)} coordinates, expected {dim}")
        for d, c in enumerate(coords):
            c = c.strip()
            if c:
                try:
                    out[k, d] = float(c)
                except ValueError as e:
                    raise ConversionError(file, record, field, f"tip {k}: {c!r} is not a number") from e
                if not np.isfinite(out[k, d]):
                    raise ConversionError(file, record, field, f"tip {k}: {c!r} is NaN or inf")
    return out


def list_frames(folder: Path) -> list[str]:
    """Sorted image file names (png / bmp / jpg) in ``folder``; frame index = position."""
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def rigid(rt: list[list[float]]) -> np.ndarray:
    """3x4 [R|t] (t in mm) -> 4x4."""
    T = np.eye(4)
    T[:3] = np.asarray(rt, np.float64)
    return T


def depth_header(path: Path, record: str) -> tuple[int, int, str]:
    """(width, height, depth_encoding) from the depth image header: 16-bit -> ``uint16_mm``
    (millimetres unverified), anything else ``unknown``."""
    try:
        with Image.open(path) as im:
            mode, size = im.mode, im.size
    except (OSError, ValueError) as e:
        raise ConversionError(path, record, "depth", f"unreadable depth image ({e})") from e
    return size[0], size[1], "uint16_mm" if mode.startswith("I;16") else "unknown"


def tips_instance(sample_id: str, tips: np.ndarray, valid: np.ndarray, K: np.ndarray, width: int, height: int,
                  file: str | os.PathLike, record: str) -> dict | None:
    """One left hand from 5 tips (mm, colour camera frame) and their validity; None when none is valid.
    kp2d = projection through the colour ``K``; unannotated joints are NaN with state 0."""
    if not valid.any():
        return None
    if (tips[valid, 2] <= 0).any():
        raise ConversionError(file, record, "3D", "fingertip behind the colour camera (z <= 0)")
    uvw = tips[valid] @ K.T
    uv = uvw[:, :2] / uvw[:, 2:3]
    idx = np.asarray(FINGER_TIPS)[valid]
    kp3d = np.full((NUM_HAND_JOINTS, 3), np.nan)
    kp2d = np.full((NUM_HAND_JOINTS, 2), np.nan)
    state = np.zeros(NUM_HAND_JOINTS, np.uint8)
    kp3d[idx], kp2d[idx], state[idx] = tips[valid], uv, STATE_UNKNOWN_VISIBILITY
    lo, hi = uv.min(0), uv.max(0)
    margin = max(BOX_MARGIN_MIN_PX, BOX_MARGIN_FRAC * float((hi - lo).max()))
    size = np.array([width, height], np.float64)
    lo, hi = np.clip(lo - margin, 0, size), np.clip(hi + margin, 0, size)
    if (hi <= lo).any():
        raise ConversionError(file, record, "bbox", f"fingertips {uv.round(1).tolist()} project outside the "
                              f"{width}x{height} image")
    return {
        "sample_id": sample_id, "instance_id": 0, "hand_side": "left", "side_source": "dataset_constant",
        "bbox_xyxy": np.concatenate([lo, hi]), "bbox_source": "keypoint_extent",
        "kp2d": kp2d, "kp2d_state": state, "kp3d": kp3d, "kp3d_state": state, "kp3d_frame": "color_camera",
    }


def median_reprojection_px(tips3d: list[np.ndarray], tips2d: list[np.ndarray], K: np.ndarray) -> float | None:
    """Median distance (px) between ``tips2d`` and the projection of ``tips3d`` through ``K`` over the
    given tips (each list holds (n, 3) / (n, 2) arrays of valid tips); None when there are none."""
    if not tips3d:
        return None
    xyz, uv = np.concatenate(tips3d), np.concatenate(tips2d)
    ok = xyz[:, 2] > 0
    if not ok.any():
        return None
    uvw = xyz[ok] @ K.T
    return round(float(np.median(np.linalg.norm(uvw[:, :2] / uvw[:, 2:3] - uv[ok], axis=1))), 3)


def tips_json(values: np.ndarray) -> list[list[float | None]]:
    """(5, d) array -> nested list for ``extra`` (NaN, i.e. an empty field, -> null)."""
    return [[None if np.isnan(v) else float(v) for v in row] for row in values]


class FingertipSequences(Converter):
    """The shared part of the fingertip-only sequence datasets (Dexter+Object, EgoDexter): sequence
    folders ``data/<Seq>/`` with frame folders, and per-sequence 2D / 3D annotation text files whose
    lines pair with the sorted frames by position."""

    sequences: tuple[str, ...] = ()
    frame_folders: tuple[str, ...] = ("color", "depth")
    splits = ("test",)

    def __init__(self) -> None:
        self._seq: dict[tuple[Path, str], dict[str, Any]] = {}

    @abc.abstractmethod
    def _files(self, src: Path, seq: str) -> dict[str, Path]:
        """{"2D": path, "3D": path} of sequence ``seq``."""

    def _sequences(self, src: Path) -> list[str]:
        return [s for s in self.sequences if (src / "data" / s / "color").is_dir()]

    def available_splits(self, src: Path) -> list[str]:
        return list(self.splits) if self._sequences(src) else []

    def missing_source(self, src: Path, splits) -> str | None:
        sequences = self._sequences(src)
        if not sequences:
            return f"data/<Seq>/color/ for any Seq of {', '.join(self.sequences)}"
        return first_missing(src, [str(p.relative_to(src)) for s in sequences for p in self._files(src, s).values()])

    def annotation_files(self, src: Path) -> list[Path]:
        return [p for s in self._sequences(src) for p in self._files(src, s).values() if p.is_file()]

    def _load(self, src: Path, seq: str) -> dict[str, Any]:
        """Annotation lines ("2D", "3D") and sorted frame file names (one key per frame folder)."""
        key = (src, seq)
        if key not in self._seq:
            data = {field: read_lines(path, field) for field, path in self._files(src, seq).items()}
            for folder in self.frame_folders:
                data[folder] = list_frames(src / "data" / seq / folder)
            self._seq[key] = data
        return self._seq[key]

    def items(self, src: Path, splits) -> list[list]:
        return [[seq, i] for seq in self._sequences(src) for i in range(len(self._load(src, seq)["color"]))]

    def counts(self, src: Path) -> dict[str, dict[str, int]]:
        """Frames and annotation lines per sequence: unequal counts mean a shifted pairing."""
        return {s: {k: len(v) for k, v in self._load(src, s).items()} for s in self._sequences(src)}
