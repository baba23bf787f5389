"""RHD, the Rendered Handpose Dataset (Zimmermann & Brox, ICCV 2017) -> unified format.

``src`` is ``RHD_published_v2/``. Reads ``<split>/anno_<split>.pickle`` (Python-2 pickle, loaded with
``encoding='latin1'``): a dict ``sample_id -> {'xyz': (42, 3) m, 'uv_vis': (42, 3) u, v px and
visibility 1/0, 'K': (3, 3) px}`` beside ``<split>/{color,depth,mask}/%05d.png`` (320x320).
Rows 0..20 are the left hand, 21..41 the right; each hand is wrist, then every finger tip -> palm,
remapped to the canonical order with :data:`RHD_TO_CANON`. kp2d is the file's uv (equal to K·xyz);
kp3d in mm; both states 2 where ``uv_vis[:, 2] == 1``, else 1 (occluded).

Hands: by default every hand with >= 1 visible keypoint (``side_source`` "annotation": the side is
the row block). With ``RHD(hands="dominant")`` only the hand with more mask pixels (left labels
2..17, right 18..33; a tie goes to the right hand, as in hand3d's BinaryDbReader) is kept, and only
if it has a visible keypoint (``mask_pixels``); without a mask the hand with more visible keypoints
(``visible_count``). A sample whose hands are all invisible is kept without instances.
Box: pixel-edge extent of the hand's mask pixels, centres +-0.5 (``mask_extent``) when the mask has pixels of that
hand, else of its visible keypoints clipped to the image (``keypoint_extent``). A mask PNG read as
three channels uses its first channel. Depth: RG8 PNG, depth_m = (R*256 + G) / 65535 * 5
(``rhd_rg8_5m``).

Unpickling is needed by design: the annotations are published only as Python pickles. A pickle can
name any importable callable, so the file is read with a restricted unpickler
(:class:`RestrictedUnpickler`) that refuses every global except those numpy arrays are pickled with
(:data:`ALLOWED_GLOBALS`: numpy's array ``_reconstruct``, ``numpy.ndarray``, ``numpy.dtype``, and
``_codecs.encode`` for latin-1 only, the form in which Python 3 writes bytes into a protocol-2
pickle). A refused global is a :class:`ConversionError` naming the file and the global; nothing the
file names is imported or called. The file is read into memory first (files over
:attr:`RHD.max_pickle_bytes` are refused unread), so a bad length field reads past the end of the
data (an error) instead of making the file reader allocate it; any failure of the unpickler on
damaged bytes (truncation, unknown opcodes, MemoryError or OverflowError on a huge length, ...) is a
ConversionError naming the file. The result must be a dict with non-negative int keys.
"""

from __future__ import annotations

import io
import json
import pickle
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from PIL import Image

from data_tools.convert import register_converter
from data_tools.convert.base import (
    ConversionError,
    Converter,
    Record,
    check_finite,
    first_missing,
    image_size,
)
from handkit.data.schema import STATE_OCCLUDED, STATE_VISIBLE
from handkit.skeleton import NUM_HAND_JOINTS

#: canon[i] = rhd_hand[RHD_TO_CANON[i]] (its own inverse); the right hand's rows are offset by 21.
RHD_TO_CANON = (0, 4, 3, 2, 1, 8, 7, 6, 5, 12, 11, 10, 9, 16, 15, 14, 13, 20, 19, 18, 17)
SIDES = ("left", "right")
#: Mask labels of each hand (inclusive): 2..17 left, 18..33 right; 0 background, 1 person.
MASK_LABELS = {"left": (2, 17), "right": (18, 33)}
HAND_MODES = ("visible", "dominant")


class _Latin1Encode:
    """``_codecs.encode`` as a Python 3 protocol-2 pickle uses it for ``bytes`` (``encode(text,
    "latin1")``), and nothing else. An instance without ``__dict__`` or slots, so a pickle's BUILD
    cannot alter it."""

    __slots__ = ()

    def __call__(self, text: Any, encoding: Any = "utf-8", errors: Any = "strict") -> bytes:
        if not isinstance(text, str) or encoding not in ("latin1", "latin-1") or errors != "strict":
            raise _RefusedGlobal(f"_codecs.encode with codec {encoding!r} (only latin1 text -> bytes is allowed)")
        return text.encode("latin-1")


#: The only globals the unpickler resolves: what numpy arrays are pickled with. ``_reconstruct`` is
#: ``numpy.core.multiarray`` in numpy < 2 and in the published Python-2 files, ``numpy._core`` in
#: numpy >= 2 (the same function, taken from ``ndarray.__reduce__`` so no deprecated module is imported).
_RECONSTRUCT = np.zeros(0).__reduce__()[0]
ALLOWED_GLOBALS: dict[tuple[str, str], Any] = {
    ("numpy.core.multiarray", "_reconstruct"): _RECONSTRUCT,
    ("numpy._core.multiarray", "_reconstruct"): _RECONSTRUCT,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("_codecs", "encode"): _Latin1Encode(),
}


class _RefusedGlobal(pickle.UnpicklingError):
    """A pickle asked for a global outside :data:`ALLOWED_GLOBALS`."""


class RestrictedUnpickler(pickle.Unpickler):
    """``pickle.Unpickler`` that resolves only :data:`ALLOWED_GLOBALS` and refuses every other global
    (so no function, class or module named by the file is imported or called)."""

    def find_class(self, module: str, name: str) -> Any:
        try:
            return ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise _RefusedGlobal(f"refused global {module}.{name} (the RHD annotations hold only dicts of "
                                 "numpy arrays)") from None

    def persistent_load(self, pid: Any) -> Any:
        raise _RefusedGlobal("refused persistent id (not used by the RHD annotations)")


def load_restricted_pickle(path: Path, max_bytes: int) -> Any:
    """Unpickle ``path`` with :class:`RestrictedUnpickler` (``encoding='latin1'`` for Python-2 files);
    ConversionError (field ``pickle``) naming the file for a refused global, a file over ``max_bytes``
    or any failure of the unpickler on damaged data."""
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise ConversionError(path, "-", "pickle", f"{size} bytes, more than the {max_bytes} an RHD annotation "
                                  "file can hold; not an RHD annotation pickle")
        data = path.read_bytes()
    except OSError as e:
        raise ConversionError(path, "-", "pickle", f"unreadable file ({e})") from e
    try:
        return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except _RefusedGlobal as e:
        raise ConversionError(path, "-", "pickle", str(e)) from e
    except Exception as e:  # damaged bytes make the unpickler fail in many ways
        # (UnpicklingError, EOFError, MemoryError / OverflowError on a huge length, UnicodeDecodeError,
        # IndexError, TypeError, AttributeError, KeyError, RecursionError, ...): all mean "not a valid pickle"
        raise ConversionError(path, "-", "pickle", f"unreadable pickle ({type(e).__name__}: {e})") from e


@register_converter
class RHD(Converter):
    name = "rhd"
    dataset = "rhd"
    version = "1"
    splits = ("training", "evaluation")
    summary = "RHD (ICCV 2017): rendered RGB-D, both hands, 21 keypoints in 2D + 3D, masks"
    source = ("https://lmb.informatik.uni-freiburg.de/resources/datasets/RenderedHandposeDataset.en.html : "
              "RHD_v1-1.zip (unzips to RHD_published_v2/)")
    layout = """\
<src>/ = RHD_published_v2/
  training/                         -> split training
    anno_training.pickle            sample id -> xyz (42, 3) m, uv_vis (42, 3), K (3, 3)
    color/<NNNNN>.png               320x320 RGB (its header gives the size)
    depth/<NNNNN>.png               (optional) depth, RG8-encoded
    mask/<NNNNN>.png                (optional) person / hand-part labels; boxes come from it when present
  evaluation/                       -> split evaluation (the same, with anno_evaluation.pickle)
The pickles are read by an unpickler that admits only numpy arrays and plain values, and refuses any
other class or function.
"""
    option_help: ClassVar[dict[str, str]] = {"hands": "visible (every hand with a visible keypoint) or dominant (only the hand with "
                            "more mask pixels, as hand3d's reader)"}

    #: refuse larger annotation files unread (the published anno_training.pickle is far smaller)
    max_pickle_bytes: int = 1 << 30

    def __init__(self, hands: str = "visible") -> None:
        """``hands``: "visible" (every hand with a visible keypoint) or "dominant" (see module doc)."""
        if hands not in HAND_MODES:
            raise ValueError(f"hands must be one of {HAND_MODES}, got {hands!r}")
        self.hands = hands
        self._anno: dict[tuple[Path, str], dict[int, Any]] = {}

    def options(self) -> dict:
        return {"hands": self.hands}

    def _anno_file(self, src: Path, split: str) -> Path:
        return src / split / f"anno_{split}.pickle"

    def available_splits(self, src: Path) -> list[str]:
        return [s for s in self.splits if self._anno_file(src, s).is_file()]

    def missing_source(self, src: Path, splits) -> str | None:
        if not splits and not self.available_splits(src):
            return "training/anno_training.pickle (or evaluation/anno_evaluation.pickle)"
        return first_missing(src, [p for s in splits or self.available_splits(src)
                                   for p in (f"{s}/anno_{s}.pickle", f"{s}/color/")])

    def annotation_files(self, src: Path) -> list[Path]:
        return [self._anno_file(src, s) for s in self.available_splits(src)]

    def _load(self, src: Path, split: str) -> dict[int, Any]:
        key = (src, split)
        if key not in self._anno:
            path = self._anno_file(src, split)
            if not path.is_file():
                raise FileNotFoundError(f"{path}: missing RHD annotation file")
            anno = load_restricted_pickle(path, self.max_pickle_bytes)
            if not isinstance(anno, dict):
                raise ConversionError(path, "-", "pickle", f"top level is a {type(anno).__name__}, expected a dict")
            bad = [k for k in anno if isinstance(k, bool) or not isinstance(k, int) or k < 0]
            if bad:
                key = repr(bad[0])[:60]
                raise ConversionError(path, key, "pickle", f"sample id {key} is not a non-negative int "
                                      f"({len(bad)} such keys)")
            self._anno[key] = anno
        return self._anno[key]

    def items(self, src: Path, splits) -> list[list]:
        return [[split, int(sid)] for split in splits for sid in sorted(self._load(src, split))]

    def _field(self, entry: Any, name: str, shape: tuple[int, int], file: Path, rec: str) -> np.ndarray:
        if not isinstance(entry, dict) or name not in entry:
            raise ConversionError(file, rec, name, "missing")
        try:
            a = np.asarray(entry[name])
        except (TypeError, ValueError) as e:
            raise ConversionError(file, rec, name, f"not an array ({e})") from e
        if a.shape != shape:
            raise ConversionError(file, rec, name, f"shape {a.shape}, expected {shape}")
        return check_finite(a, file, rec, name)

    def _read_mask(self, path: Path, rec: str, width: int, height: int) -> np.ndarray:
        """(H, W) uint8 label image."""
        try:
            with Image.open(path) as im:
                mask = np.asarray(im)
        except (OSError, ValueError) as e:
            raise ConversionError(path, rec, "mask", f"unreadable mask ({e})") from e
        if mask.ndim == 3:
            mask = mask[..., 0]
        if mask.shape != (height, width):
            raise ConversionError(path, rec, "mask", f"size {mask.shape[::-1]}, image is {width}x{height}")
        return mask

    def convert(self, src: Path, item: list) -> Record:
        split, sid = item
        file = self._anno_file(src, split)
        rec = f"{sid}"
        entry = self._load(src, split)[sid]
        xyz = self._field(entry, "xyz", (2 * NUM_HAND_JOINTS, 3), file, rec)
        uv_vis = self._field(entry, "uv_vis", (2 * NUM_HAND_JOINTS, 3), file, rec)
        K = self._field(entry, "K", (3, 3), file, rec)
        name = f"{sid:05d}.png"
        image_path = f"{split}/color/{name}"
        width, height = image_size(src / image_path, f"{split}/{sid:05d}")
        depth_path, mask_path = f"{split}/depth/{name}", f"{split}/mask/{name}"
        has_depth, has_mask = (src / depth_path).is_file(), (src / mask_path).is_file()
        depth_w, depth_h = image_size(src / depth_path, f"{split}/{sid:05d}") if has_depth else (None, None)
        mask = self._read_mask(src / mask_path, rec, width, height) if has_mask else None
        sample_id = f"rhd/{split}/{sid:05d}"

        hands, pixels = [], {}
        for h, side in enumerate(SIDES):
            rows = [h * NUM_HAND_JOINTS + j for j in RHD_TO_CANON]
            lo, hi = MASK_LABELS[side]
            pixels[side] = (mask >= lo) & (mask <= hi) if mask is not None else None
            visible = uv_vis[rows, 2] == 1
            hands.append({"side": side, "xyz": xyz[rows], "uv": uv_vis[rows, :2], "visible": visible})
        if self.hands == "dominant":
            if mask is not None:
                left_wins = pixels["left"].sum() > pixels["right"].sum()
                side_source = "mask_pixels"
            else:
                left_wins = hands[0]["visible"].sum() > hands[1]["visible"].sum()
                side_source = "visible_count"
            hands = [hands[0] if left_wins else hands[1]]
        else:
            side_source = "annotation"

        instances = []
        for hand in hands:
            if not hand["visible"].any():
                continue
            kp3d = hand["xyz"] * 1000.0  # m -> mm
            if (kp3d[:, 2] <= 0).any():
                raise ConversionError(file, rec, "xyz", f"{hand['side']} hand joint behind the camera (z <= 0)")
            kp2d = hand["uv"]
            hand_px = pixels[hand["side"]]
            if hand_px is not None and hand_px.any():
                ys, xs = np.nonzero(hand_px)
                box = np.array([xs.min() - 0.5, ys.min() - 0.5, xs.max() + 0.5, ys.max() + 0.5], np.float64)
                bbox_source = "mask_extent"
            else:
                vis = kp2d[hand["visible"]]
                box = np.clip(np.concatenate([vis.min(0), vis.max(0)]), 0, [width, height, width, height])
                bbox_source = "keypoint_extent"
            state = np.where(hand["visible"], STATE_VISIBLE, STATE_OCCLUDED).astype(np.uint8)
            instances.append({
                "sample_id": sample_id, "instance_id": len(instances), "hand_side": hand["side"],
                "side_source": side_source, "bbox_xyxy": box, "bbox_source": bbox_source,
                "kp2d": kp2d, "kp2d_state": state, "kp3d": kp3d, "kp3d_state": state, "kp3d_frame": "color_camera",
            })

        extra = {} if mask is None else {f"mask_pixels_{s}": int(p.sum()) for s, p in pixels.items()}
        sample = {
            "sample_id": sample_id, "dataset": self.dataset, "split": split, "sequence": None, "frame_index": sid,
            "image_path": image_path, "image_width": width, "image_height": height,
            "depth_path": depth_path if has_depth else None, "depth_encoding": "rhd_rg8_5m" if has_depth else None,
            "depth_width": depth_w, "depth_height": depth_h,
            "mask_path": mask_path if has_mask else None, "K": K, "extra": json.dumps(extra),
        }
        return Record(sample, instances)

    def manifest_extra(self, src: Path) -> dict[str, Any]:
        return {"hands": self.hands, "rhd_to_canon": list(RHD_TO_CANON),
                "depth": "RG8 PNG: depth_m = (R*256 + G) / 65535 * 5.0",
                "mask_labels": "0 background, 1 person, 2..17 left hand, 18..33 right hand"}
