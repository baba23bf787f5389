"""Palm frame and finger bend angles of a 21-joint hand (SPEC §6), and the inverse re-posing.

Joints (..., 21, 3) in :mod:`handkit.skeleton` order, any length unit; angles in rad; rotation
matrices (..., 3, 3) with the frame axes as columns.
"""

from __future__ import annotations

import numpy as np

from handkit.skeleton import HAND_PARENTS


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (..., 3); cheaper than np.cross on small arrays."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        -1,
    )


def _norm(v: np.ndarray) -> np.ndarray:
    """Euclidean length over the last axis, keepdims."""
    return np.sqrt((v * v).sum(-1, keepdims=True))


def palm_frame(joints: np.ndarray, side: str) -> np.ndarray:
    """Palm rotation matrix (SPEC §6 "Orientation from 3D joints"), (..., 21, 3) -> (..., 3, 3).

    ``n = normalise((P5 - P0) x (P17 - P0))`` is the palm normal, ``d = normalise(P_M - P0)``
    with P_M the mean of P5, P9, P13, made orthogonal to n; the columns are ``[d, n x d, n]``.
    Left-hand convention: a left hand is a mirror image, so the cross product above points out
    of the *back* of a left hand; it is negated for ``side="left"`` so that n always points out
    of the palm (palmar), d towards the fingers, and the frame is right-handed for both sides.
    For mirrored joints ``M J`` (M a reflection) the left frame is ``M R diag(1, -1, 1)``:
    the same palmar and distal axes, and the third axis ulnar on a right hand, radial on a left.
    """
    if side not in ("left", "right"):
        raise ValueError(f"palm_frame: side must be 'left' or 'right', got {side!r}")
    j = np.asarray(joints, dtype=np.float64)
    if j.shape[-2:] != (21, 3):
        raise ValueError(f"palm_frame: joints must have shape (..., 21, 3), got {j.shape}")
    p0 = j[..., 0, :]
    n = _cross(j[..., 5, :] - p0, j[..., 17, :] - p0)
    if side == "left":
        n = -n
    n = n / _norm(n)
    d = (j[..., 5, :] + j[..., 9, :] + j[..., 13, :]) / 3.0 - p0
    d = d - (d * n).sum(-1, keepdims=True) * n
    d = d / _norm(d)
    return np.stack([d, _cross(n, d), n], axis=-1)


def _angle_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unsigned angle (...,) rad between vectors (..., 3), robust near 0 and pi."""
    return np.arctan2(_norm(_cross(u, v))[..., 0], (u * v).sum(-1))


def finger_bend_angles(joints: np.ndarray) -> np.ndarray:
    """Hand joints (..., 21, 3) -> (..., 6) rad, in ``INSPIRE_COMMANDS`` order (SPEC §6 f4):
    ``(rθ1, bθ1, bθ5, bθ9, bθ13, bθ17)``.

    ``bθj`` is the bending at joint j: the angle between the bone into j (parent -> j) and the
    bone out of it (j -> child), 0 for a straight chain. ``rθ1`` is the thumb rotation: the angle,
    seen along the palm's distal axis d (wrist -> mean of P5, P9, P13), between the thumb
    metacarpal (P1 -> P2) and the radial direction (P17 -> P5); 0 with the thumb in the palm plane
    beside the index, pi/2 with it pointing straight out of the palm. Both are unsigned, so the
    result is the same for a hand and its mirror image (no side needed).
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.shape[-2:] != (21, 3):
        raise ValueError(f"finger_bend_angles: joints must have shape (..., 21, 3), got {j.shape}")
    bases = np.array([1, 5, 9, 13, 17])
    parents = np.array([0, 0, 0, 0, 0])
    into = j[..., bases, :] - j[..., parents, :]
    out = j[..., bases + 1, :] - j[..., bases, :]
    bends = _angle_between(into, out)  # (..., 5)
    d = (j[..., 5, :] + j[..., 9, :] + j[..., 13, :]) / 3.0 - j[..., 0, :]
    d = d / _norm(d)

    def across_d(v):
        return v - (v * d).sum(-1, keepdims=True) * d

    rotation = _angle_between(across_d(j[..., 2, :] - j[..., 1, :]), across_d(j[..., 5, :] - j[..., 17, :]))
    return np.concatenate([rotation[..., None], bends], -1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def set_finger_bends(joints: np.ndarray, angles: np.ndarray, side: str) -> np.ndarray:
    """Re-pose a hand so that :func:`finger_bend_angles` returns ``angles``: the inverse of it.

    joints (..., 21, 3), angles (..., 6) rad in ``INSPIRE_COMMANDS`` order -> joints (..., 21, 3).
    The wrist and the index..little bases (hence the palm frame) stay; bone lengths are kept;
    every finger becomes straight beyond its base. A finger's first bone turns from its metacarpal
    direction towards the palm (``side`` gives the palmar normal) by its bend angle. The thumb
    metacarpal keeps its elevation from the palm's distal axis and is turned about that axis to
    the requested rotation; the thumb CMC (joint 1) then moves on its sphere about the wrist,
    towards where it was, until the CMC bend is the requested one.
    """
    j = np.array(joints, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    if a.shape[-1:] != (6,):
        raise ValueError(f"set_finger_bends: angles must have shape (..., 6), got {a.shape}")
    n = palm_frame(j, side)[..., :, 2]
    d = _unit(j[..., [5, 9, 13], :].mean(-2) - j[..., 0, :])
    lengths = np.linalg.norm(j[..., 1:, :] - j[..., list(HAND_PARENTS[1:]), :], axis=-1)  # bone into joint c: c - 1

    def straight(base: int, direction: np.ndarray) -> None:
        for k in range(1, 4):
            j[..., base + k, :] = j[..., base + k - 1, :] + lengths[..., base + k - 1, None] * direction

    for f, base in enumerate((5, 9, 13, 17)):
        u = _unit(j[..., base, :] - j[..., 0, :])
        w = _unit(n - (n * u).sum(-1, keepdims=True) * u)
        theta = a[..., 2 + f, None]
        straight(base, np.cos(theta) * u + np.sin(theta) * w)
    e1 = j[..., 5, :] - j[..., 17, :]
    e1 = _unit(e1 - (e1 * d).sum(-1, keepdims=True) * d)
    e2 = _unit(n - (n * e1).sum(-1, keepdims=True) * e1)
    rho, bend = a[..., 0, None], a[..., 1, None]
    phi = _angle_between(d, j[..., 2, :] - j[..., 1, :])[..., None]
    v = np.cos(phi) * d + np.sin(phi) * (np.cos(rho) * e1 + np.sin(rho) * e2)
    u1_old = _unit(j[..., 1, :] - j[..., 0, :])
    w1 = _unit(u1_old - (u1_old * v).sum(-1, keepdims=True) * v)
    j[..., 1, :] = j[..., 0, :] + lengths[..., 0, None] * (np.cos(bend) * v + np.sin(bend) * w1)
    straight(1, v)
    return j
