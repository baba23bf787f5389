"""Surface of the hand model: tissue radii, palm slab, forearm stub, and the tapered capsules of a posed hand.

All in mm in the hand frame of :mod:`handkit.hand.kinematics` (right hand; a left hand mirrored x -> -x).
"""

from __future__ import annotations

import numpy as np

from handkit.hand.kinematics import FINGER_CHAINS, MIRROR

#: Soft-tissue radius at each of the 4 joints of a finger chain (base .. tip), mm.
JOINT_RADII = np.array(
    [
        [13.0, 11.0, 9.8, 8.6],
        [10.0, 9.0, 8.1, 7.2],
        [10.3, 9.3, 8.3, 7.5],
        [9.6, 8.7, 7.8, 7.0],
        [8.6, 7.8, 7.0, 6.3],
    ]
)
#: Radius at the wrist joint, mm.
WRIST_RADIUS = 17.0

#: Palm slab in the right-hand frame (mm): a convex outline in the z = 0 plane (wrist radial side,
#: thenar, index..little MCP, hypothenar, wrist ulnar side), thickened by +-PALM_HALF_THICKNESS
#: with rounded edges.
PALM_OUTLINE = np.array(
    [
        [15.0, 6.0, 0.0],
        [24.0, 30.0, 0.0],
        [27.0, 84.0, 0.0],
        [5.0, 91.0, 0.0],
        [-14.0, 85.0, 0.0],
        [-31.0, 74.0, 0.0],
        [-29.0, 40.0, 0.0],
        [-15.0, 6.0, 0.0],
    ]
)
PALM_HALF_THICKNESS = 11.0
_WRIST_ENDS = np.array([[-13.0, 5.0, 0.0], [13.0, 5.0, 0.0]])
_WEB_ROOT = np.array([20.0, 54.0, 2.0])
#: Forearm stub for crops, from the wrist towards -y: (end point, radius at wrist, at end).
FOREARM_STUB = (np.array([0.0, -120.0, 0.0]), 22.0, 27.0)

PART_SKIN, PART_NAIL = 0, 1


def palm_faces(scale: float, side: str) -> np.ndarray:
    """(2, 8, 3) palmar and dorsal face polygons of the palm slab in the hand frame, mm."""
    m = MIRROR if side == "left" else np.eye(3)
    outline = PALM_OUTLINE * scale @ m
    off = np.array([0.0, 0.0, PALM_HALF_THICKNESS * scale])
    return np.stack([outline + off, outline - off])


def hand_capsules(
    joints: np.ndarray, frames: np.ndarray, scale: float, side: str, detail: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Tapered capsules of one hand in its own frame -> (A (n, 3), B (n, 3), rA (n,), rB (n,), part (n,)).

    Fingers, nails, the rounded rim of the palm slab (see :func:`palm_faces`), the
    thumb web and the wrist.

    ``joints`` (21, 3), ``frames`` (5, 3, 3, 3) from :func:`forward_kinematics` for ``side``; radii
    in mm scaled by ``scale``; part is :data:`PART_SKIN` or :data:`PART_NAIL`. ``detail=False``
    leaves out the nails (for hands only a few dozen pixels tall).
    """
    m = MIRROR if side == "left" else np.eye(3)
    radii = JOINT_RADII * scale
    a, b, ra, rb, part = [], [], [], [], []

    def add(p, q, rp, rq, kind=PART_SKIN):
        a.append(p), b.append(q), ra.append(rp), rb.append(rq), part.append(kind)

    for f in range(5):
        ch = FINGER_CHAINS[f]
        for k in range(3):
            p, q = joints[ch[k]], joints[ch[k + 1]]
            if k == 2:  # pull the distal capsule back so its round end touches the tip joint
                q = q - frames[f, 2][:, 1] * radii[f, 3]
            add(p, q, radii[f, k], radii[f, k + 1])
        if not detail:
            continue
        dorsal = -frames[f, 2][:, 2]
        dip, tip = joints[ch[2]], joints[ch[3]]
        rn = 0.5 * radii[f, 3]
        add(
            dip + 0.4 * (tip - dip) + dorsal * 0.6 * radii[f, 3],
            tip - frames[f, 2][:, 1] * 1.3 * radii[f, 3] + dorsal * 0.55 * radii[f, 3],
            rn,
            rn,
            PART_NAIL,
        )
    ht = PALM_HALF_THICKNESS * scale
    outline = PALM_OUTLINE * scale @ m
    for p, q in zip(outline, np.roll(outline, -1, 0)):
        add(p, q, ht, ht)
    add(_WEB_ROOT * scale @ m, joints[2], 8.0 * scale, 8.0 * scale)
    wr = _WRIST_ENDS * scale @ m
    add(wr[0], wr[1], WRIST_RADIUS * scale, WRIST_RADIUS * scale)
    return np.array(a), np.array(b), np.array(ra), np.array(rb), np.array(part)
