"""The two values that cross the capture chain: a :class:`Frame` from a source and a
:class:`HandDetection` from a backend. Units: px (0-based, pixel centres at integers), mm, s."""

from __future__ import annotations

import dataclasses

import numpy as np

from handkit.skeleton import NUM_HAND_JOINTS

#: Sides a detection may carry (``unknown``: the backend could not tell).
DETECTION_SIDES = ("left", "right", "unknown")


@dataclasses.dataclass(frozen=True)
class Frame:
    """One camera frame.

    index: frame number in its source (0-based); t: capture time, s; rgb: (H, W, 3) uint8, RGB
    order; depth: (H, W) mm registered to ``rgb`` (uint16 or float32, 0 = invalid) or None; K:
    (3, 3) colour intrinsics, px, or None when the source does not know them; name: where the frame
    came from (file path, ``video.mp4#12``, ``camera:0#12``), for error messages; origin: the file
    it came from relative to the source's root (an image of a folder, a dataset's image path, a
    photo's, video's or bag's file name), what records name; None for a camera.
    """

    index: int
    t: float
    rgb: np.ndarray
    depth: np.ndarray | None = None
    K: np.ndarray | None = None
    name: str = ""
    origin: str | None = None

    def __post_init__(self):
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3 or self.rgb.dtype != np.uint8:
            raise ValueError(f"{self.name or 'frame'}: rgb must be (H, W, 3) uint8, got "
                             f"{self.rgb.shape} {self.rgb.dtype}")
        if self.depth is not None and self.depth.shape != self.rgb.shape[:2]:
            raise ValueError(f"{self.name or 'frame'}: depth {self.depth.shape} does not match rgb {self.rgb.shape[:2]}")
        if self.K is not None and np.asarray(self.K).shape != (3, 3):
            raise ValueError(f"{self.name or 'frame'}: K must be (3, 3), got {np.asarray(self.K).shape}")


@dataclasses.dataclass(frozen=True)
class HandDetection:
    """One hand a backend found in a frame.

    box: (4,) xyxy px; side: one of :data:`DETECTION_SIDES`, the owner's anatomical side; score:
    detector confidence in [0, 1]; kp2d: (21, 2) px in the canonical joint order
    (:mod:`handkit.skeleton`), NaN where not estimated; kp3d_rel: (21, 3) mm, camera axes, wrist
    at the origin, NaN where not estimated; gesture / gesture_prob: the classifier's label and
    probability, or None; side_source: where the side came from when not the backend's own
    estimate (``body``: the body-side rule of :mod:`handkit.capture.body_pose`), else None.
    """

    box: np.ndarray
    side: str
    score: float
    kp2d: np.ndarray
    kp3d_rel: np.ndarray
    gesture: str | None = None
    gesture_prob: float | None = None
    side_source: str | None = None

    def __post_init__(self):
        if self.side not in DETECTION_SIDES:
            raise ValueError(f"HandDetection.side must be one of {DETECTION_SIDES}, got {self.side!r}")
        for name, shape in (("box", (4,)), ("kp2d", (NUM_HAND_JOINTS, 2)), ("kp3d_rel", (NUM_HAND_JOINTS, 3))):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"HandDetection.{name}: expected shape {shape}, got {value.shape}")
            object.__setattr__(self, name, value)
