"""The gesture classifier's crop step (paper B, SPEC §5), shared by training and inference: the
hand box enlarged by a margin, the background removed by a depth gate around the hand's median
depth, the RGB and depth crops resized to the classifier's input. Units: px, mm."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class GestureCrop:
    """rgb (S, S, 3) uint8 with the background set to 0; depth (S, S) float32 mm, 0 outside the
    gate or where invalid; hand (S, S) bool, the pixels kept; median_mm the hand's median depth
    (:func:`hand_median_depth`; NaN when the box held no valid depth: then nothing is gated out of
    the RGB)."""

    rgb: np.ndarray
    depth: np.ndarray
    hand: np.ndarray
    median_mm: float


def enlarged_box(box: np.ndarray, margin_px: float, width: int, height: int) -> tuple[int, int, int, int]:
    """xyxy px box grown by ``margin_px`` on every side and clipped to the image -> integer pixel
    bounds (x0, y0, x1, y1), x1 / y1 exclusive (pixels whose centres lie inside the grown box)."""
    x0, y0, x1, y1 = (float(v) for v in box)
    if not np.isfinite([x0, y0, x1, y1]).all() or x1 <= x0 or y1 <= y0:
        raise ValueError(f"enlarged_box: box must be finite with x1 > x0, y1 > y0, got {list(box)}")
    bounds = (np.ceil(x0 - margin_px), np.ceil(y0 - margin_px),
              np.floor(x1 + margin_px) + 1, np.floor(y1 + margin_px) + 1)
    x0i, y0i = max(int(bounds[0]), 0), max(int(bounds[1]), 0)
    x1i, y1i = min(int(bounds[2]), width), min(int(bounds[3]), height)
    if x1i <= x0i or y1i <= y0i:
        raise ValueError(f"enlarged_box: box {list(box)} lies outside the {width}x{height} image")
    return x0i, y0i, x1i, y1i


#: Percentile of the box's valid depths taken as the hand's near surface (robust to a few noisy
#: near pixels) by :func:`hand_median_depth`.
NEAR_PERCENTILE = 5.0


def hand_median_depth(depth: np.ndarray, gate_mm: float) -> float:
    """The hand's median depth in a box, mm: the hand is the nearest surface, so the median is
    taken over the valid depths (> 0) within ``gate_mm`` behind the box's near surface (the
    :data:`NEAR_PERCENTILE` percentile). A plain median of the box would be the background's
    wherever the background fills most of the box. NaN when no depth is valid."""
    d = depth[depth > 0]
    if d.size == 0:
        return float("nan")
    near = float(np.percentile(d, NEAR_PERCENTILE))
    return float(np.median(d[(d >= near) & (d <= near + gate_mm)]))


def gesture_crop(rgb: np.ndarray, depth: np.ndarray | None, box: np.ndarray, size: int, margin_px: float = 5.0,
                 gate_mm: float = 200.0) -> GestureCrop:
    """Crop one hand for the classifier.

    rgb (H, W, 3) uint8; depth (H, W) mm registered to it (0 = invalid) or None (no gate: every
    pixel kept, depth crop all 0); box (4,) xyxy px; size: the classifier's input side.
    The box grows by ``margin_px`` per side (paper B: 5 px); a pixel is the hand when its depth is
    valid and within ``gate_mm / 2`` of the hand's median depth in the grown box
    (:func:`hand_median_depth`, the nearest surface's). Both crops are
    resized to ``size``² (the box's aspect is not kept, as paper B resizes the box to the input):
    RGB bilinear, depth and mask nearest (no depth is invented between hand and background).
    """
    h, w = rgb.shape[:2]
    x0, y0, x1, y1 = enlarged_box(box, margin_px, w, h)
    patch = rgb[y0:y1, x0:x1]
    if depth is None:
        hand = np.ones(patch.shape[:2], bool)
        d = np.zeros(patch.shape[:2], np.float32)
        median = float("nan")
    else:
        d = depth[y0:y1, x0:x1].astype(np.float32)
        valid = d > 0
        median = hand_median_depth(d, gate_mm)
        hand = valid & (np.abs(d - median) <= gate_mm / 2) if valid.any() else np.ones_like(valid)
        d = np.where(hand & valid, d, 0.0).astype(np.float32)
    kept = np.where(hand[..., None], patch, 0).astype(np.uint8)
    rgb_out = cv2.resize(kept, (size, size), interpolation=cv2.INTER_LINEAR)
    depth_out = cv2.resize(d, (size, size), interpolation=cv2.INTER_NEAREST)
    hand_out = cv2.resize(hand.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST).astype(bool)
    return GestureCrop(rgb_out, depth_out, hand_out, median)


#: Depth input value off the hand (background and invalid depth): the gate's far edge.
OFF_HAND = 1.0


def depth_input(crop: GestureCrop, gate_mm: float) -> np.ndarray:
    """The depth stream's input (1, S, S) float32: the hand's depth relative to its median, scaled
    to [-1, 1] over the gate (``(d - median) / (gate_mm / 2)``, near < 0), :data:`OFF_HAND` (the
    far edge) off the hand, so no hand pixel (a pixel at the median is 0) looks like background.
    All :data:`OFF_HAND` when the crop had no valid depth."""
    if not np.isfinite(crop.median_mm):
        return np.full((1, *crop.depth.shape), OFF_HAND, np.float32)
    rel = np.where(crop.depth > 0, (crop.depth - crop.median_mm) / (gate_mm / 2), OFF_HAND)
    return rel.astype(np.float32)[None]
