"""Depth images: decode each stored encoding (schema.DEPTH_ENCODINGS) to millimetres."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def load_depth_mm(path: Path, encoding: str | None) -> np.ndarray | None:
    """Depth image -> float mm (RHD RG8 rule, uint16 mm; 'unknown' returned as stored); None if unreadable."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        return None
    if encoding == "rhd_rg8_5m":
        # depth_m = (R * 256 + G) / 65535 * 5 (DATASETS.md, RHD); cv2 stores BGR
        return (raw[..., 2].astype(np.float64) * 256 + raw[..., 1]) / 65535.0 * 5000.0
    if raw.ndim == 3:
        raw = raw[..., 0]
    return raw.astype(np.float64)
