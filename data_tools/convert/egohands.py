"""EgoHands (Bambach et al., ICCV 2015) -> unified format.

Reads ``metadata.mat`` (``loadmat(...)['video'][0]``: 48 structs with ``video_id, partner_video_id,
ego_viewer_id, partner_id, location_id, activity_id, labelled_frames``; ``labelled_frames`` is a
1x100 struct with ``frame_num, myleft, myright, yourleft, yourright``, each hand an Nx2 ``[x y]``
polygon in Matlab 1-based px, or empty). Images: ``_LABELLED_SAMPLES/<video_id>/frame_%04d.jpg``
(``frame_num`` = frame index in the original video; a ``video_id`` that is not a plain folder name,
e.g. holding ``/`` or ``..``, is a ConversionError, so no image path leaves the root). The
per-folder ``polygons.mat`` duplicates the metadata polygons and is not read. One sample per
labelled frame (frames without hands included), up to 4 hands: ``my*`` -> owner ``self`` (camera
wearer), ``your*`` -> ``other``; left/right is the owner's anatomical side from the field name
(``side_source`` "annotation").

Splits: the official ICCV 2015 "Main Split" by video name (TEST 8 / VALID 4 / TRAIN the rest) as
``test`` / ``val`` / ``train``. The names were derived from getMetaBy.m's positional index assuming
metadata.mat lists the videos alphabetically (unverified); when all 48 videos are present the
converter checks that assumption and records the result in the manifest (``main_split_check``).

With ``split_rule="random"`` (``--option split_rule=random``) frames are instead assigned at random,
as many third-party conversions do (e.g. 10 % test): each labelled frame (video id, position k in
``labelled_frames``) falls in ``test`` / ``val`` / ``train`` by a seeded hash, so the split is
deterministic, independent of which other frames are present, and mixes frames of one video across
splits (optimistic numbers: neighbouring frames are near-duplicates). Do not compare its AP with
official-split results; the manifest records the rule.

Polygon: kept, 0-based (``xy - 1``), not clipped. Box: the official getBoundingBoxes rule on the
1-based polygon, ``x0 = max(1, round(min x))``, ``x1 = min(W, round(max x))`` (same for y, Matlab
round = half away from zero), an inclusive 1-based pixel range. It is converted to 0-based
continuous xyxy with pixel centres at integers: ``[x0 - 1.5, y0 - 1.5, x1 - 0.5, y1 - 0.5]`` (width
``x1 - x0 + 1`` as in the official ``[x y w h]``). The clamp uses the image size W x H read from the
image header (1280 x 720 in the release), not a hard-coded size.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import scipy.io

from data_tools.convert import register_converter
from data_tools.convert.base import (
    ConversionError,
    Converter,
    Record,
    check_finite,
    first_missing,
    image_size,
)

METADATA = "metadata.mat"
#: hand field -> (hand_side, owner)
HAND_FIELDS = {"myleft": ("left", "self"), "myright": ("right", "self"),
               "yourleft": ("left", "other"), "yourright": ("right", "other")}
MAIN_SPLIT = {
    "test": ("CARDS_COURTYARD_B_T", "CARDS_OFFICE_S_B", "CHESS_COURTYARD_B_T", "CHESS_LIVINGROOM_T_H",
             "JENGA_LIVINGROOM_S_T", "JENGA_OFFICE_H_T", "PUZZLE_COURTYARD_H_T", "PUZZLE_LIVINGROOM_T_B"),
    "val": ("CARDS_LIVINGROOM_S_H", "CHESS_COURTYARD_H_S", "JENGA_COURTYARD_T_S", "PUZZLE_OFFICE_S_T"),
}
#: getMetaBy.m's 'MainSplit' logical index over the 48 videos in metadata order (rows TEST, VALID).
MAIN_SPLIT_INDEX = {
    "test": "100000000010100000010000000000100100010000010000",
    "val": "000000100000010000000000000100000000000000000010",
}
SPLIT_RULES = ("official", "random")
VIDEO_INFO = ("partner_video_id", "ego_viewer_id", "partner_id", "location_id", "activity_id")


def _mat_str(value: Any) -> str:
    """A loadmat char array (``array(['ABC'])``, possibly empty) -> str."""
    a = np.asarray(value).reshape(-1)
    return str(a[0]) if a.size else ""


def _plain_name(name: str) -> bool:
    """True for one path component: non-empty, not ``.`` / ``..``, no separator or NUL."""
    return bool(name) and name not in (".", "..") and not any(c in name for c in "/\\\0")


def _matlab_round(v: float) -> int:
    """Matlab ``round``: halves away from zero."""
    return int(np.sign(v) * np.floor(abs(v) + 0.5))


def official_split(video_id: str) -> str:
    for split, names in MAIN_SPLIT.items():
        if video_id in names:
            return split
    return "train"


@register_converter
class EgoHands(Converter):
    name = "egohands"
    dataset = "egohands"
    version = "1"
    splits = ("train", "val", "test")
    summary = "EgoHands (ICCV 2015): egocentric RGB, up to 4 hands (owner, side), polygons"
    source = ("http://vision.soic.indiana.edu/projects/egohands/ : egohands_data.zip (about 1.3 GB; it has no "
              "top-level folder, so unzip it into one)")
    layout = f"""\
<src>/                              the unzipped egohands_data.zip
  {METADATA}                      struct 'video': the 48 videos, their labelled frames and hand polygons
  _LABELLED_SAMPLES/<VIDEO_ID>/
    frame_<NNNN>.jpg                each labelled frame (NNNN = frame_num; its header gives the size)
(polygons.mat and the Matlab scripts are not read)
"""
    option_help: ClassVar[dict[str, str]] = {
        "split_rule": "official (the ICCV 2015 Main Split by video) or random (per frame; not comparable)",
        "test_fraction": "split_rule=random: fraction of frames in test",
        "val_fraction": "split_rule=random: fraction of frames in val",
        "seed": "split_rule=random: seed of the per-frame hash",
    }

    def __init__(self, split_rule: str = "official", test_fraction: float = 0.1, val_fraction: float = 0.0,
                 seed: int = 0) -> None:
        """``split_rule``: "official" (ICCV 2015 Main Split by video) or "random" (per frame, fractions below)."""
        if split_rule not in SPLIT_RULES:
            raise ValueError(f"split_rule must be one of {SPLIT_RULES}, got {split_rule!r}")
        if not (0.0 <= test_fraction and 0.0 <= val_fraction and test_fraction + val_fraction < 1.0):
            raise ValueError(f"need 0 <= test_fraction, val_fraction and a sum < 1, got {test_fraction}, {val_fraction}")
        self.split_rule, self.test_fraction, self.val_fraction, self.seed = split_rule, test_fraction, val_fraction, seed
        self._videos: dict[Path, dict[str, Any]] = {}

    def options(self) -> dict:
        if self.split_rule == "official":
            return {"split_rule": "official"}
        return {"split_rule": "random", "test_fraction": self.test_fraction, "val_fraction": self.val_fraction,
                "seed": self.seed}

    def split_of(self, video_id: str, k: int) -> str:
        """The split of the ``k``-th labelled frame of ``video_id`` under this converter's rule."""
        if self.split_rule == "official":
            return official_split(video_id)
        digest = hashlib.sha256(f"{self.seed}/{video_id}/{k}".encode()).digest()
        u = int.from_bytes(digest[:8], "big") / 2.0**64
        if u < self.test_fraction:
            return "test"
        return "val" if u < self.test_fraction + self.val_fraction else "train"

    def missing_source(self, src: Path, splits) -> str | None:
        return first_missing(src, [METADATA, "_LABELLED_SAMPLES/"])

    def annotation_files(self, src: Path) -> list[Path]:
        return [src / METADATA]

    def _load(self, src: Path) -> dict[str, Any]:
        """video_id -> the video's struct (numpy void with the metadata fields), in metadata order."""
        if src not in self._videos:
            path = src / METADATA
            if not path.is_file():
                raise FileNotFoundError(f"{path}: missing EgoHands metadata.mat")
            # a damaged .mat makes scipy raise many types (TypeError, ZeroDivisionError, MemoryError, ...)
            try:
                video = scipy.io.loadmat(path)["video"][0]
            except Exception as e:
                raise ConversionError(path, "-", "video", f"unreadable metadata ({e!r})") from e
            missing = {"video_id", "labelled_frames", *VIDEO_INFO} - set(video.dtype.names or ())
            if missing:
                raise ConversionError(path, "-", "video", f"struct lacks fields {sorted(missing)}")
            self._videos[src] = {_mat_str(v["video_id"]): v for v in video}
        return self._videos[src]

    def _all_items(self, src: Path) -> list[list]:
        return [[vid, k] for vid, v in self._load(src).items() for k in range(v["labelled_frames"].size)]

    def available_splits(self, src: Path) -> list[str]:
        present = {self.split_of(vid, k) for vid, k in self._all_items(src)}
        return [s for s in self.splits if s in present]

    def items(self, src: Path, splits) -> list[list]:
        return [[vid, k] for vid, k in self._all_items(src) if self.split_of(vid, k) in splits]

    def _hand(self, poly: np.ndarray, width: int, height: int, file: Path, rec: str, field: str) -> dict:
        """One hand from its 1-based Nx2 [x y] polygon: 0-based polygon and the official box."""
        if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 1:
            raise ConversionError(file, rec, field, f"polygon shape {poly.shape}, expected (N, 2)")
        poly = check_finite(poly, file, rec, field)
        x0 = max(1, _matlab_round(poly[:, 0].min()))
        y0 = max(1, _matlab_round(poly[:, 1].min()))
        x1 = min(width, _matlab_round(poly[:, 0].max()))
        y1 = min(height, _matlab_round(poly[:, 1].max()))
        if x0 > x1 or y0 > y1:
            raise ConversionError(file, rec, field, f"polygon outside the {width}x{height} image")
        side, owner = HAND_FIELDS[field]
        return {"hand_side": side, "side_source": "annotation", "owner": owner,
                "bbox_xyxy": np.array([x0 - 1.5, y0 - 1.5, x1 - 0.5, y1 - 0.5]),
                "bbox_source": "polygon_extent",
                "polygon": poly - 1.0}

    def convert(self, src: Path, item: list) -> Record:
        video_id, k = item
        video = self._load(src)[video_id]
        frame = video["labelled_frames"].reshape(-1)[k]
        file = src / METADATA
        rec = f"{video_id}/{k}"
        if not _plain_name(video_id):
            raise ConversionError(file, rec, "video_id", f"{video_id!r} is not a plain folder name (a path, '..' "
                                  "or an empty name would leave _LABELLED_SAMPLES)")
        try:
            frame_num = int(np.asarray(frame["frame_num"]).item())
        except (ValueError, TypeError) as e:
            raise ConversionError(file, rec, "frame_num", f"not a scalar ({e})") from e
        rec = f"{video_id}/frame_{frame_num:04d}"
        image_path = f"_LABELLED_SAMPLES/{video_id}/frame_{frame_num:04d}.jpg"
        width, height = image_size(src / image_path, rec)
        sid = f"egohands/{video_id}/{frame_num:04d}"
        hands = []
        for field in HAND_FIELDS:
            if field not in frame.dtype.names:
                raise ConversionError(file, rec, field, "labelled_frames lacks the field")
            try:
                poly = np.asarray(frame[field], np.float64)
            except (ValueError, TypeError) as e:
                raise ConversionError(file, rec, field, f"not a numeric polygon ({e})") from e
            if poly.size:
                hands.append({"sample_id": sid, "instance_id": len(hands),
                              **self._hand(poly, width, height, file, rec, field)})
        extra = {f: _mat_str(video[f]) for f in VIDEO_INFO}
        sample = {
            "sample_id": sid, "dataset": self.dataset, "split": self.split_of(video_id, k),
            "sequence": video_id, "frame_index": frame_num, "image_path": image_path,
            "image_width": width, "image_height": height, "extra": json.dumps(extra),
        }
        return Record(sample, hands)

    def _split_check(self, src: Path) -> str:
        ids = list(self._load(src))
        if len(ids) != 48:
            return f"not checked ({len(ids)} videos, need 48)"
        by_index = {vid: next((s for s, bits in MAIN_SPLIT_INDEX.items() if bits[i] == "1"), "train")
                    for i, vid in enumerate(ids)}
        differ = sorted(v for v in ids if by_index[v] != official_split(v))
        if differ:
            return f"getMetaBy positional index disagrees with the names for {differ}; names used"
        return "getMetaBy positional index agrees with the names"

    def manifest_extra(self, src: Path) -> dict[str, Any]:
        return {
            "pixel_convention": "Matlab 1-based polygon coordinates converted to 0-based (subtract 1)",
            "bbox_rule": "getBoundingBoxes: x0=max(1,round(min x)), x1=min(W,round(max x)) (same for y, "
                         "W x H from the image header), 1-based inclusive -> 0-based "
                         "[x0-1.5, y0-1.5, x1-0.5, y1-0.5]",
            "split_rule": ("official ICCV 2015 Main Split by video name" if self.split_rule == "official" else
                           f"random per frame (seeded hash of seed/video_id/k): test {self.test_fraction}, "
                           f"val {self.val_fraction}, seed {self.seed}; not comparable with the official split"),
            "main_split_check": self._split_check(src),
        }
