"""FreiHAND (Zimmermann et al., ICCV 2019) -> unified format.

Reads ``<split>_K.json`` ([N][3][3]), ``<split>_xyz.json`` ([N][21][3], metres, camera frame),
``<split>_scale.json`` ([N], metres) and ``training_mano.json`` ([N][1][61], kept raw) beside
``training/rgb/%08d.jpg``. Training images come in four versions sharing one annotation:
image id = base id + N * v for v in (gs, hom, sample, auto); only versions whose image exists are
converted; masks (``training/mask/%08d.jpg``) exist for the base id. The evaluation split needs the
evaluation release (``evaluation_xyz.json``). Joint order is already canonical (identity map);
all hands are right hands; 2D = projection of 3D through K, visibility unknown (state 3).
Box: extent of the projected joints, clipped to the image (``keypoint_extent``).

The JSON files are read strictly: a file that is not UTF-8 or not JSON, a top level that is not a
list, and an entry of the wrong shape or type (a list where ``scale`` holds a number, a ragged or
non-numeric ``K`` / ``xyz`` / ``mano``) are :class:`ConversionError` naming the file, the record and the
field. The record of a training image names its version, e.g. ``00000123 (hom)``: the four versions
share one annotation entry but are separate samples (and separate ``errors.csv`` rows).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from data_tools.convert import register_converter
from data_tools.convert.base import (
    ConversionError,
    Converter,
    Record,
    check_finite,
    first_missing,
    image_size,
    json_kind,
)
from handkit.data.schema import STATE_UNKNOWN_VISIBILITY
from handkit.skeleton import NUM_HAND_JOINTS

VERSIONS = ("gs", "hom", "sample", "auto")
#: per-sample shape of each JSON file's entries (``mano`` also accepts a flat 61)
ENTRY_SHAPES = {"K": (3, 3), "xyz": (NUM_HAND_JOINTS, 3), "scale": (), "mano": (1, 61)}


def read_json(path: Path) -> Any:
    """The parsed JSON file ``path``; ConversionError (field ``json``) when unreadable, not UTF-8 or not JSON."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ConversionError(path, "-", "json", f"unreadable file ({e})") from e
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConversionError(path, "-", "json", f"not UTF-8 text (invalid byte at offset {e.start})") from e
    try:
        return json.loads(text)
    except ValueError as e:  # JSONDecodeError, or an integer literal past Python's digit limit
        raise ConversionError(path, "-", "json", f"invalid JSON ({e})") from e
    except RecursionError as e:
        raise ConversionError(path, "-", "json", "invalid JSON (nested too deeply)") from e


def json_array(value: Any, shape: tuple[int, ...], file: Path, record: str, field: str) -> np.ndarray:
    """A JSON value that must be numbers nested exactly as ``shape`` (``()``: one number) as float64;
    ConversionError naming the first entry of the wrong type or length, or a NaN / inf."""

    def walk(v: Any, depth: int, where: str) -> None:
        what = f"entry {where}" if where else "the value"
        if depth == len(shape):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConversionError(file, record, field, f"{what} is {json_kind(v)}, expected a number")
            return
        if not isinstance(v, list):
            raise ConversionError(file, record, field, f"{what} is {json_kind(v)}, expected a list of {shape[depth]} "
                                  f"(shape {shape})")
        if len(v) != shape[depth]:
            raise ConversionError(file, record, field, f"{what} has {len(v)} entries, expected {shape[depth]} "
                                  f"(shape {shape})")
        for i, x in enumerate(v):
            walk(x, depth + 1, f"{where}[{i}]")

    walk(value, 0, "")
    try:
        return check_finite(value, file, record, field)
    except OverflowError as e:  # an integer literal too large for a float
        raise ConversionError(file, record, field, f"number out of range ({e})") from e


@register_converter
class FreiHAND(Converter):
    name = "freihand"
    dataset = "freihand"
    version = "1"
    splits = ("training", "evaluation")
    summary = "FreiHAND (ICCV 2019): RGB, 21 keypoints in 3D + MANO, right hands"
    source = ("https://lmb.informatik.uni-freiburg.de/projects/freihand/ : FreiHAND_pub_v2.zip; the evaluation "
              "ground truth is FreiHAND_pub_v2_eval.zip, unzipped into the same folder")
    layout = """\
<src>/ = FreiHAND_pub_v2/
  training_K.json                   [N][3][3] px          -> split training
  training_xyz.json                 [N][21][3] m
  training_scale.json               [N] m
  training_mano.json                [N][1][61] (kept raw)
  training/rgb/<NNNNNNNN>.jpg       id + N * v for the versions gs, hom, sample, auto (those present)
  training/mask/<NNNNNNNN>.jpg      (optional) the masks of the base ids
  evaluation_K.json  evaluation_xyz.json  evaluation_scale.json     -> split evaluation
  evaluation/rgb/<NNNNNNNN>.jpg     (evaluation_xyz.json comes with FreiHAND_pub_v2_eval.zip)
(training_verts.json and the evaluation release's other files are not read)
"""

    def __init__(self) -> None:
        self._anno: dict[tuple[Path, str], dict[str, Any]] = {}

    def _files(self, src: Path, split: str) -> dict[str, Path]:
        names = {"K": f"{split}_K.json", "xyz": f"{split}_xyz.json", "scale": f"{split}_scale.json"}
        if split == "training":
            names["mano"] = "training_mano.json"
        return {k: src / v for k, v in names.items()}

    def available_splits(self, src: Path) -> list[str]:
        return [s for s in self.splits if (src / f"{s}_xyz.json").is_file()]

    def missing_source(self, src: Path, splits) -> str | None:
        if not splits and not self.available_splits(src):
            return "training_xyz.json (or evaluation_xyz.json of the evaluation release)"
        return first_missing(src, [p for s in splits or self.available_splits(src)
                                   for p in [f.name for f in self._files(src, s).values()] + [f"{s}/rgb/"]])

    def annotation_files(self, src: Path) -> list[Path]:
        return [p for s in self.splits for p in self._files(src, s).values() if p.is_file()]

    def _load(self, src: Path, split: str) -> dict[str, Any]:
        key = (src, split)
        if key not in self._anno:
            anno = {}
            for field, path in self._files(src, split).items():
                if not path.is_file():
                    hint = " (part of the FreiHAND_pub_v2_eval release)" if split == "evaluation" else ""
                    raise FileNotFoundError(f"{path}: missing FreiHAND annotation file{hint}")
                anno[field] = read_json(path)
                if not isinstance(anno[field], list):
                    raise ConversionError(path, "-", field, f"top level is {json_kind(anno[field])}, expected a list "
                                          "with one entry per sample")
            n = len(anno["K"])
            for field, values in anno.items():
                if len(values) != n:
                    raise ConversionError(self._files(src, split)[field], "-", field, f"{len(values)} entries, K has {n}")
            self._anno[key] = anno
        return self._anno[key]

    def items(self, src: Path, splits) -> list[list]:
        out = []
        for split in splits:
            n = len(self._load(src, split)["K"])
            rgb = src / split / "rgb"
            present = {p.name for p in rgb.iterdir()} if rgb.is_dir() else set()
            versions = VERSIONS if split == "training" else VERSIONS[:1]
            for v in range(len(versions)):
                out += [[split, base, v] for base in range(n) if f"{base + n * v:08d}.jpg" in present]
        return out

    def convert(self, src: Path, item: list) -> Record:
        split, base, v = item
        anno = self._load(src, split)
        files = self._files(src, split)
        n = len(anno["K"])
        image_id = base + n * v
        version = (VERSIONS if split == "training" else VERSIONS[:1])[v]
        rec = f"{base:08d} ({version})"  # the entry index in the JSON files, and which of its images
        K = json_array(anno["K"][base], ENTRY_SHAPES["K"], files["K"], rec, "K")
        kp3d = json_array(anno["xyz"][base], ENTRY_SHAPES["xyz"], files["xyz"], rec, "xyz") * 1000.0  # m -> mm
        scale = float(json_array(anno["scale"][base], ENTRY_SHAPES["scale"], files["scale"], rec, "scale"))
        if (kp3d[:, 2] <= 0).any():
            raise ConversionError(files["xyz"], rec, "xyz", "joint behind the camera (z <= 0)")
        image_path = f"{split}/rgb/{image_id:08d}.jpg"
        width, height = image_size(src / image_path, f"{split}/{image_id:08d}")
        uvw = kp3d @ K.T
        kp2d = uvw[:, :2] / uvw[:, 2:3]
        lo = np.clip(kp2d.min(0), 0, [width, height])
        hi = np.clip(kp2d.max(0), 0, [width, height])
        mask = f"{split}/mask/{base:08d}.jpg"
        extra = {"sample_version": version, "base_id": base, "scale_m": scale}
        sid = f"freihand/{split}/{image_id:08d}"
        sample = {
            "sample_id": sid, "dataset": self.dataset, "split": split, "sequence": None, "frame_index": image_id,
            "image_path": image_path, "image_width": width, "image_height": height,
            "mask_path": mask if (src / mask).is_file() else None, "K": K, "extra": json.dumps(extra),
        }
        mano = None
        if "mano" in anno:
            raw = anno["mano"][base]
            shape = ENTRY_SHAPES["mano"] if not (isinstance(raw, list) and len(raw) == 61) else (61,)
            mano = json_array(raw, shape, files["mano"], rec, "mano").reshape(-1)
        state = np.full(NUM_HAND_JOINTS, STATE_UNKNOWN_VISIBILITY, np.uint8)
        hand = {
            "sample_id": sid, "instance_id": 0, "hand_side": "right", "side_source": "dataset_constant",
            "bbox_xyxy": np.concatenate([lo, hi]), "bbox_source": "keypoint_extent",
            "kp2d": kp2d, "kp2d_state": state, "kp3d": kp3d, "kp3d_state": state, "kp3d_frame": "color_camera",
            "mano": mano,
        }
        return Record(sample, [hand])

    def manifest_extra(self, src: Path) -> dict[str, Any]:
        return {"mano": "raw 61 floats per hand (pose 48, shape 10, 3 more: v2 global translation, unverified)",
                "sample_versions": list(VERSIONS)}
