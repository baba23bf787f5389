"""Grid image of dataset samples with boxes, side labels, hand and body skeletons (and depth with its
colour bar in mm)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from handkit import viz
from handkit.checks import check_number
from handkit.data.depth import load_depth_mm
from handkit.data.schema import HandDataset, read_dataset
from handkit.data.transforms import IMAGENET_MEAN, IMAGENET_STD
from handkit.outputs import atomic_output_file

MISSING_COLOR = (60, 60, 60)
#: image formats a preview can be written as (OpenCV picks the encoder from the extension)
PREVIEW_EXTENSIONS = (".png", ".jpg", ".jpeg", ".webp", ".bmp", ".tif", ".tiff")
#: largest preview grid: samples drawn, tile side in px
MAX_PREVIEW_SAMPLES = 1024
MAX_TILE_SIZE = 2048


def check_preview_settings(out: Path, n: int, cols: int, size: int) -> None:
    """ValueError naming the option when a preview setting is out of range or the format unknown."""
    if out.suffix.lower() not in PREVIEW_EXTENSIONS:
        raise ValueError(f"{out}: unknown image extension {out.suffix!r}; use one of {', '.join(PREVIEW_EXTENSIONS)}")
    check_number("--n", n, 1, MAX_PREVIEW_SAMPLES, integer=True)
    check_number("--cols", cols, 1, MAX_PREVIEW_SAMPLES, integer=True)
    check_number("--size (px)", size, 16, MAX_TILE_SIZE, integer=True)


def colorbar_width(size: int) -> int:
    """Width (px) of the depth colour bar beside a ``size`` px depth tile."""
    return max(40, size // 4)


def _placeholder(width: int, height: int, text: str) -> np.ndarray:
    img = np.full((max(height, 1), max(width, 1), 3), MISSING_COLOR, np.uint8)
    return viz.draw_label(img, text, (2, img.shape[0] // 2), (0, 0, 255))


def _select(ds: HandDataset, n: int, split: str | None, seed: int) -> np.ndarray:
    rows = np.arange(len(ds.samples))
    if split is not None:
        rows = rows[np.asarray(ds.samples.column("split").to_pylist(), object) == split]
    if len(rows) == 0:
        raise ValueError(f"no samples{'' if split is None else f' in split {split!r}'}")
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(rows, size=min(n, len(rows)), replace=False))


def _rows_by_sample(tab: pa.Table, sample_ids: list[str]) -> dict[str, list[int]]:
    """Row indices of ``tab`` for each of ``sample_ids``."""
    mask = pc.is_in(tab.column("sample_id"), pa.array(sample_ids)).to_numpy(zero_copy_only=False)
    rows = np.flatnonzero(mask)
    out: dict[str, list[int]] = {s: [] for s in sample_ids}
    for r, sid in zip(rows.tolist(), tab.column("sample_id").take(pa.array(rows)).to_pylist()):
        out[sid].append(r)
    return out


def render_preview(
    root: str | os.PathLike,
    *,
    n: int = 16,
    cols: int = 4,
    split: str | None = None,
    seed: int = 0,
    size: int = 256,
    depth: bool = False,
) -> np.ndarray:
    """BGR grid of ``n`` random samples, each a ``size`` square; with ``depth`` the colourised depth
    (:func:`handkit.viz.colorize_depth`, near = red, no depth = black) beside it, then its colour bar
    in mm (:func:`colorbar_width` px wide; its scale is that sample's nearest depth .. 99th percentile).

    The grid has min(cols, count) columns and ceil(count / columns) rows of the count drawn samples.
    """
    ds = read_dataset(root)
    chosen = _select(ds, n, split, seed)
    samples = ds.samples.take(pa.array(chosen)).to_pylist()
    sample_ids = [s["sample_id"] for s in samples]
    inst_rows = _rows_by_sample(ds.instances, sample_ids)
    boxes = ds.array("instances", "bbox_xyxy")
    kp2d = ds.array("instances", "kp2d")
    state = ds.array("instances", "kp2d_state")
    sides = ds.instances.column("hand_side").to_pylist()
    body_rows = _rows_by_sample(ds.bodies, sample_ids) if ds.bodies is not None else {}
    thickness = max(1, size // 128)

    tiles = []
    for s in samples:
        img = cv2.imread(str(ds.resolve(s["image_path"])), cv2.IMREAD_COLOR)
        if img is None:
            img = _placeholder(s["image_width"], s["image_height"], "image missing")
        tile, scale, offset = viz.letterbox(img, size, size)
        for r in body_rows.get(s["sample_id"], []):
            body = ds.bodies.slice(r, 1).to_pylist()[0]
            pts = np.asarray(body["kp2d"], np.float64).reshape(-1, 2) * scale + offset
            viz.draw_body(tile, pts, body["kp2d_state"], thickness=thickness, radius=thickness + 1)
        for r in inst_rows[s["sample_id"]]:
            viz.draw_hand_instance(
                tile, boxes[r] * scale + np.tile(offset, 2), sides[r], kp2d[r] * scale + offset, state[r],
                thickness=thickness,
            )
        viz.draw_label(tile, s["sample_id"], (0, size - 1), (30, 30, 30), scale=0.3, text_color=(255, 255, 255))
        if depth:
            d = None if s["depth_path"] is None else load_depth_mm(ds.resolve(s["depth_path"]), s["depth_encoding"])
            scale_mm = None if d is None else viz.depth_range(d)
            if scale_mm is None:
                d_img = _placeholder(size, size, "no depth")
                bar = np.full((size, colorbar_width(size), 3), 255, np.uint8)
            else:
                d_img = viz.colorize_depth(d, scale_mm)
                bar = viz.depth_colorbar(size, colorbar_width(size), scale_mm)
            tile = np.concatenate([tile, viz.letterbox(d_img, size, size)[0], bar], axis=1)
        tiles.append(tile)
    return viz.grid(tiles, min(cols, len(tiles)))


def write_preview(root: str | os.PathLike, out: str | os.PathLike, force: bool = False, **kwargs) -> tuple[int, int]:
    """Render :func:`render_preview` to the image file ``out`` (through the output guard: never inside
    the dataset, never over a file no handkit tool wrote unless ``force``); returns its (width, height)."""
    out = Path(out)
    check_preview_settings(out, kwargs.get("n", 16), kwargs.get("cols", 4), kwargs.get("size", 256))
    ds_root = Path(root)
    img = render_preview(root, **kwargs)
    with atomic_output_file(out, "handkit-data preview", inputs=[ds_root], force=force) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise OSError(f"{out}: OpenCV could not encode the preview as {out.suffix}")
    return img.shape[1], img.shape[0]


def render_gesture_preview(
    root: str | os.PathLike, classes: str, *, per_class: int = 6, split: str | None = None, seed: int = 0,
    size: int = 96, input_size: int = 112, margin_px: float = 5.0, gate_mm: float = 200.0,
) -> np.ndarray:
    """BGR grid of the gesture classifier's inputs: one row per class of the class set ``classes``,
    ``per_class`` random hands of that class, each the gated RGB crop beside its depth input
    (:class:`handkit.data.gesture_datamodule.GestureDataset`, no augmentation; depth -1..1 over
    the gate shown near = bright (viridis), off-hand black). A class with no hand shows a placeholder."""
    from handkit.data.gesture_crop import OFF_HAND
    from handkit.data.gesture_datamodule import GestureDataset
    from handkit.hand.gestures import class_set

    ds = read_dataset(root)
    cs = class_set(classes)
    splits = [split] if split else sorted(set(ds.samples.column("split").to_pylist()))
    parts = []
    for name in splits:
        try:
            parts.append(GestureDataset(ds, name, cs, input_size, margin_px, gate_mm, cache_images=False))
        except ValueError:  # a split without any hand of the class set
            continue
    if not parts:
        raise ValueError(f"{root}: no hand labelled with a gesture of class set {classes!r}")
    rng = np.random.default_rng(seed)
    rows = []
    for c, label in enumerate(cs.labels):
        picks = [(p, i) for p in parts for i in np.flatnonzero(p.labels == c)]
        chosen = [picks[k] for k in rng.choice(len(picks), min(per_class, len(picks)), replace=False)] if picks else []
        tiles = []
        for p, i in chosen:
            item = p[int(i)]
            rgb = (item["rgb"].transpose(1, 2, 0) * IMAGENET_STD + IMAGENET_MEAN) * 255
            rgb = cv2.cvtColor(np.clip(rgb, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
            d = item["depth"][0]
            on_hand = (d < OFF_HAND)[..., None].astype(np.uint8)
            d_img = cv2.applyColorMap(np.clip(127.5 - 127.5 * d, 0, 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS) * on_hand
            tile = np.concatenate([cv2.resize(rgb, (size, size)), cv2.resize(d_img, (size, size),
                                   interpolation=cv2.INTER_NEAREST)], axis=1)
            tiles.append(tile)
        tiles += [_placeholder(2 * size, size, "none")] * (per_class - len(tiles))
        row = np.concatenate(tiles, axis=1)
        head = np.full((size, max(size // 2, 40), 3), 255, np.uint8)
        viz.draw_label(head, label, (2, size // 2), (255, 255, 255), scale=0.6, text_color=(0, 0, 0))
        rows.append(np.concatenate([head, row], axis=1))
    return np.concatenate(rows, axis=0)


def write_gesture_preview(root: str | os.PathLike, out: str | os.PathLike, classes: str, force: bool = False,
                          **kwargs) -> tuple[int, int]:
    """Render :func:`render_gesture_preview` to ``out`` through the output guard; returns (width, height)."""
    out = Path(out)
    check_preview_settings(out, kwargs.get("per_class", 6), 1, kwargs.get("size", 96))
    img = render_gesture_preview(root, classes, **kwargs)
    with atomic_output_file(out, "handkit-data preview", inputs=[Path(root)], force=force) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise OSError(f"{out}: OpenCV could not encode the preview as {out.suffix}")
    return img.shape[1], img.shape[0]
