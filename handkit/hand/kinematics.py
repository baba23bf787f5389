"""Kinematic model of a 21-joint hand: adult bone lengths, joint limits, vectorised forward kinematics.

Hand frame (right hand, mm): origin at the wrist, +y distal (wrist -> middle MCP), +x radial (towards
the thumb), +z palmar (out of the palm). It is right-handed. A left hand is the mirror image
``x -> -x`` of a right hand (a reflection, not a rotation), so its chirality is truly opposite.

Joint angles, degrees, shape (..., 5, 4), fingers in order thumb, index, middle, ring, little:

- fingers: (MCP flexion, MCP abduction, PIP flexion, DIP flexion); flexion bends towards the palm,
  abduction > 0 turns the finger towards the thumb side.
- thumb: (CMC flexion, CMC abduction, MCP flexion, IP flexion); CMC flexion swings the thumb across
  the palm towards the little finger, CMC abduction > 0 lifts it palmar, away from the palm plane.
"""

from __future__ import annotations

import numpy as np

from handkit.rotations import rot_x, rot_y, rot_z
from handkit.skeleton import HAND_BONES

#: Finger base joint positions (thumb CMC, then index..little MCP) in the right-hand frame, mm.
BASE_POSITIONS = np.array(
    [
        [21.0, 24.0, 7.0],
        [25.0, 86.0, 0.0],
        [5.0, 90.0, 0.0],
        [-14.0, 84.0, 0.0],
        [-31.0, 74.0, 0.0],
    ]
)
#: Bone lengths per finger (base -> 2nd, 2nd -> 3rd, 3rd -> tip), mm, typical adult.
BONE_LENGTHS = np.array(
    [
        [44.0, 32.0, 27.0],  # thumb metacarpal, proximal, distal (+ pulp)
        [39.0, 23.0, 20.0],  # index proximal, middle, distal
        [44.0, 27.0, 21.0],
        [41.0, 26.0, 21.0],
        [32.0, 19.0, 19.0],
    ]
)
#: Joint limits, degrees, shape (5, 4, 2) = (finger, angle, [min, max]).
_FINGER_LIMITS = [[-20.0, 90.0], [-20.0, 20.0], [0.0, 110.0], [0.0, 80.0]]
JOINT_LIMITS = np.array(
    [
        [[-25.0, 50.0], [-15.0, 60.0], [-10.0, 60.0], [-15.0, 80.0]],  # thumb CMC flex, CMC abd, MCP, IP
        _FINGER_LIMITS,
        _FINGER_LIMITS,
        _FINGER_LIMITS,
        _FINGER_LIMITS,
    ]
)
#: Per-sample isotropic hand scale range (1.0 = the lengths above).
SCALE_RANGE = (0.8, 1.2)

#: Rest direction of each finger's base bone in the palm plane, degrees towards the thumb side.
_FINGER_SPLAY = (0.0, 5.0, 0.0, -5.0, -10.0)
#: Thumb base frame: metacarpal direction 48 deg radial from +y, tilted 15 deg palmar, and the
#: thumb pronated 75 deg about its own axis so that it flexes across the palm.
_THUMB_SPLAY, _THUMB_TILT, _THUMB_PRONATION = 48.0, 15.0, -75.0

#: Joint indices of each finger chain (base, 2nd, 3rd, tip), canonical order.
FINGER_CHAINS = np.array([[1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12], [13, 14, 15, 16], [17, 18, 19, 20]])
MIRROR = np.diag([-1.0, 1.0, 1.0])


def _base_frames() -> np.ndarray:
    """(5, 3, 3) rest orientation of each finger's base bone in the hand frame (columns x, y, z)."""
    frames = [rot_z(np.radians(-s)) for s in _FINGER_SPLAY]
    frames[0] = (
        rot_z(np.radians(-_THUMB_SPLAY))
        @ rot_x(np.radians(_THUMB_TILT))
        @ rot_y(np.radians(_THUMB_PRONATION))
    )
    return np.stack(frames)


BASE_FRAMES = _base_frames()


def clip_to_limits(angles: np.ndarray) -> np.ndarray:
    """Clip (..., 5, 4) joint angles in degrees to :data:`JOINT_LIMITS`."""
    return np.clip(angles, JOINT_LIMITS[..., 0], JOINT_LIMITS[..., 1])


def forward_kinematics(
    angles: np.ndarray, scale: np.ndarray | float = 1.0, side: str = "right"
) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles (..., 5, 4) deg -> joints (..., 21, 3) mm and bone frames (..., 5, 3, 3, 3).

    ``scale`` (...,) multiplies every length. ``frames[..., f, k]`` is the orientation (columns
    lateral, distal, palmar) of bone k of finger f; for ``side="left"`` joints and frames are
    mirrored (x -> -x), so the frames of a left hand are left-handed.
    """
    a = np.radians(np.asarray(angles, np.float64))
    batch = a.shape[:-2]
    s = np.broadcast_to(np.asarray(scale, np.float64), batch)[..., None, None]
    r0 = BASE_FRAMES @ rot_z(-a[..., 1]) @ rot_x(a[..., 0])  # (..., 5, 3, 3) base bone
    r1 = r0 @ rot_x(a[..., 2])
    r2 = r1 @ rot_x(a[..., 3])
    frames = np.stack([r0, r1, r2], -3)  # (..., 5, 3, 3, 3)
    steps = frames[..., 1] * (BONE_LENGTHS * s)[..., None]  # distal axis * length, (..., 5, 3, 3)
    base = BASE_POSITIONS * s  # (..., 5, 3)
    chain = np.concatenate([base[..., None, :], base[..., None, :] + np.cumsum(steps, -2)], -2)
    joints = np.zeros((*batch, 21, 3))
    joints[..., FINGER_CHAINS.reshape(-1), :] = chain.reshape(*batch, 20, 3)
    if side == "left":
        joints = joints @ MIRROR
        frames = MIRROR @ frames
    elif side != "right":
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return joints, frames


def bone_length_range() -> tuple[np.ndarray, np.ndarray]:
    """(20,) min and max bone lengths in mm over the scale range, HAND_BONES order."""
    nominal, _ = forward_kinematics(np.zeros((5, 4)))
    lengths = np.array([np.linalg.norm(nominal[c] - nominal[p]) for p, c in HAND_BONES])
    return lengths * SCALE_RANGE[0], lengths * SCALE_RANGE[1]
