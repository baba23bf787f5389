"""Canonical hand and body skeletons: every module takes its joint facts from here.

Hand: 21 joints, wrist first, each finger base -> tip (SPEC §1, DATASETS "Canonical 21-joint order").
Body: 10 upper-body keypoints (SPEC §2) and the body forward-kinematics tree that places a hand
point beyond each wrist.
"""

from __future__ import annotations

import numpy as np

HAND_JOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)
NUM_HAND_JOINTS = len(HAND_JOINT_NAMES)
FINGER_NAMES: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")

#: Parent of each joint in the kinematic tree (-1 for the wrist root).
HAND_PARENTS: tuple[int, ...] = (
    -1,
    0, 1, 2, 3,
    0, 5, 6, 7,
    0, 9, 10, 11,
    0, 13, 14, 15,
    0, 17, 18, 19,
)
#: The 20 parent -> child bones, ordered by child index.
HAND_BONES: tuple[tuple[int, int], ...] = tuple((p, c) for c, p in enumerate(HAND_PARENTS) if p >= 0)

#: Joints of the palm and of each finger, the parts of the cascade (SPEC §4).
HAND_PARTS: dict[str, tuple[int, ...]] = {
    "palm": (0, 1, 5, 9, 13, 17),
    "thumb": (2, 3, 4),
    "index": (6, 7, 8),
    "middle": (10, 11, 12),
    "ring": (14, 15, 16),
    "little": (18, 19, 20),
}
PART_NAMES: tuple[str, ...] = tuple(HAND_PARTS)

#: Joint index of each finger's base point (CMC for the thumb, MCP for the others) and tip.
FINGER_BASES: tuple[int, ...] = (1, 5, 9, 13, 17)
FINGER_TIPS: tuple[int, ...] = (4, 8, 12, 16, 20)

#: Named joints used by root / scale conventions.
WRIST = 0
INDEX_MCP = 5
MIDDLE_MCP = 9
LITTLE_MCP = 17
REFERENCE_BONES: dict[str, tuple[int, int]] = {
    "index_mcp_pip": (5, 6),
    "middle_mcp_pip": (9, 10),
    "wrist_middle_mcp": (0, 9),
}
ROOT_JOINTS: dict[str, int] = {"wrist": WRIST, "middle_mcp": MIDDLE_MCP}

SIDES: tuple[str, ...] = ("left", "right", "unknown")
SIDE_SWAP: dict[str, str] = {"left": "right", "right": "left", "unknown": "unknown"}

# --------------------------------------------------------------------------- body
BODY_KEYPOINT_NAMES: tuple[str, ...] = (
    "nose", "neck",
    "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
    "left_hip", "right_hip",
)
NUM_BODY_KEYPOINTS = len(BODY_KEYPOINT_NAMES)
BODY_FORMAT = "handkit_upper10"
BODY_BONES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (1, 3), (2, 4), (3, 5), (4, 6), (5, 7), (1, 8), (1, 9),
)
#: Index permutation that maps body keypoints onto the mirrored body (left <-> right).
BODY_FLIP_PERM: tuple[int, ...] = (0, 1, 3, 2, 5, 4, 7, 6, 9, 8)
#: (wrist, elbow) body indices of each side: the body FK tree's upper-limb chains (SPEC §2).
BODY_ARM_CHAINS: dict[str, tuple[int, int]] = {"left": (6, 4), "right": (7, 5)}


def hand_point_from_arm(wrist: np.ndarray, elbow: np.ndarray, ratio: float) -> np.ndarray:
    """Body FK hand point P_hand = P_wrist + r (P_wrist - P_elbow) (SPEC §2), any (..., D) arrays."""
    return wrist + ratio * (wrist - elbow)


def bone_vectors(joints):
    """(..., 21, D) joints (numpy array or torch tensor) -> (..., 20, D) child - parent vectors in
    HAND_BONES order."""
    parents = [p for p, _ in HAND_BONES]
    children = [c for _, c in HAND_BONES]
    return joints[..., children, :] - joints[..., parents, :]
