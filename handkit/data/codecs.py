"""Target encoders: keypoints -> Gaussian heatmaps.

Pixel convention everywhere: 0-based, pixel centres at integer coordinates. A point at input pixel
``u`` lands at heatmap pixel ``(u + 0.5) / stride - 0.5``.
"""

from __future__ import annotations

import numpy as np


def to_heatmap_coords(uv: np.ndarray, stride: float) -> np.ndarray:
    """(..., 2) input px -> heatmap px for an output ``stride`` times smaller."""
    return (uv + 0.5) / stride - 0.5


def gaussian_heatmaps(points: np.ndarray, valid: np.ndarray, size: tuple[int, int], sigma: float) -> np.ndarray:
    """Unnormalised Gaussians (peak 1) at ``points``.

    points: (J, 2) heatmap px (x, y); valid: (J,) bool; size: (h, w). Returns (J, h, w) float32, zero
    for invalid joints.
    """
    h, w = size
    xs = np.arange(w, dtype=np.float32)
    ys = np.arange(h, dtype=np.float32)
    pts = np.asarray(points, np.float32)
    gx = np.exp(-((xs[None, :] - pts[:, :1]) ** 2) / (2 * sigma**2))  # (J, w)
    gy = np.exp(-((ys[None, :] - pts[:, 1:2]) ** 2) / (2 * sigma**2))  # (J, h)
    maps = gy[:, :, None] * gx[:, None, :]
    maps[~np.asarray(valid, bool)] = 0.0
    return maps.astype(np.float32)
