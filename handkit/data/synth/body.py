"""Procedural upper body facing the camera: 10 keypoints, arm poses, hand orientations, capsules.

Body frame before placement (mm): origin at the neck, x towards the person's LEFT (so the person's
left hand appears on the image's right), y down, z away from the camera (the person faces -z).
Keypoints follow :data:`handkit.skeleton.BODY_KEYPOINT_NAMES`.
"""

from __future__ import annotations

import numpy as np

from handkit.rotations import rot_x, rot_y, rot_z

#: Keypoints of the neutral body (nose, neck, shoulders L/R, elbows/wrists filled per sample, hips).
_NOSE = np.array([0.0, -150.0, -95.0])
_SHOULDER = np.array([185.0, 25.0, 5.0])  # person's left; the right one has x negated
_HIP = np.array([125.0, 480.0, 10.0])
UPPER_ARM_MM, FOREARM_MM = 290.0, 255.0
#: Body height spanned in the frame (top of head to hips), mm, for the camera placement.
_TOP_Y, _BOTTOM_Y = -250.0, 500.0
WRIST_INDEX = {"left": 6, "right": 7}
_SIGN = {"left": 1.0, "right": -1.0}
#: Torso slab: convex outline (shoulders to hips) in the z = 20 mm plane, +-80 mm thick, rounded rim.
_TORSO_OUTLINE = np.array(
    [[150.0, 40.0, 20.0], [-150.0, 40.0, 20.0], [-125.0, 470.0, 20.0], [125.0, 470.0, 20.0]]
)
TORSO_HALF_THICKNESS = 80.0
#: Tissue radius at each keypoint (mm) for the visibility test.
KEYPOINT_RADII = np.array([15.0, 42.0, 58.0, 58.0, 40.0, 40.0, 28.0, 28.0, 70.0, 70.0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _arm(rng: np.random.Generator, side: str, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random gesturing arm of ``side`` -> shoulder, elbow, wrist (3,) in the body frame, mm."""
    sg = _SIGN[side]
    shoulder = _SHOULDER * [sg, 1.0, 1.0] * scale
    fwd, out = np.radians(rng.uniform(0, 70)), np.radians(rng.uniform(5, 40))
    upper = np.array([sg * np.sin(out), np.cos(out) * np.cos(fwd), -np.cos(out) * np.sin(fwd)])
    elbow = shoulder + UPPER_ARM_MM * scale * upper
    target = np.array([sg * rng.uniform(-120, 330), rng.uniform(-200, 420), rng.uniform(-430, -150)]) * scale
    wrist = elbow + FOREARM_MM * scale * _unit(target - elbow)
    return shoulder, elbow, wrist


def _hand_rotation(rng: np.random.Generator, elbow: np.ndarray, wrist: np.ndarray) -> np.ndarray:
    """(3, 3) hand-frame -> body-frame rotation: fingers continue the forearm, palm mostly shown."""
    y = _unit(wrist - elbow)
    ref = np.array([0.0, 0.0, -1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    z = _unit(ref - ref @ y * y)
    R = np.stack([np.cross(y, z), y, z], 1)
    roll = rng.uniform(-100, 100) + (180.0 if rng.random() < 0.3 else 0.0)
    return (
        R
        @ rot_y(np.radians(roll))
        @ rot_x(np.radians(rng.uniform(-35, 35)))
        @ rot_z(np.radians(rng.uniform(-15, 15)))
    )


def sample_upper_body(rng: np.random.Generator, K: np.ndarray, width: int, height: int) -> dict:
    """Random body pose placed in front of camera K -> dict with camera-frame values.

    ``kp3d`` (10, 3) mm, ``hand_rotation`` {side: (3, 3) hand frame -> camera}, ``scale`` (body size
    factor), ``anchors`` {name: (3,)} extra capsule end points (head, hair, nose, eyes), ``torso``
    (4, 3) outline of the torso slab and ``torso_normal`` (3,) its plane normal.
    """
    scale = rng.uniform(0.88, 1.12)
    kp = np.zeros((10, 3))
    kp[0] = _NOSE * scale
    kp[8], kp[9] = _HIP * scale, _HIP * [-1.0, 1.0, 1.0] * scale
    rot = {}
    for side in ("left", "right"):
        i = 0 if side == "left" else 1
        kp[2 + i], kp[4 + i], kp[6 + i] = _arm(rng, side, scale)
        rot[side] = _hand_rotation(rng, kp[4 + i], kp[6 + i])
    anchors = {
        "head_top": np.array([0.0, -205.0, 5.0]) * scale,
        "head_low": np.array([0.0, -140.0, 5.0]) * scale,
        "hair_top": np.array([0.0, -225.0, 28.0]) * scale,
        "hair_low": np.array([0.0, -170.0, 32.0]) * scale,
        "nose_root": np.array([0.0, -165.0, -75.0]) * scale,
        "neck_top": np.array([0.0, -110.0, 15.0]) * scale,
        "eye_left": np.array([32.0, -168.0, -62.0]) * scale,
        "eye_right": np.array([-32.0, -168.0, -62.0]) * scale,
    }
    torso = _TORSO_OUTLINE * scale
    R = rot_y(np.radians(rng.uniform(-25, 25))) @ rot_x(np.radians(rng.uniform(-8, 8)))
    span = (_BOTTOM_Y - _TOP_Y) * scale
    dist = K[1, 1] * span / (height * rng.uniform(0.6, 0.95))
    v_mid = K[1, 2] + rng.uniform(-0.08, 0.08) * height
    t = np.array(
        [
            rng.uniform(-0.12, 0.12) * width * dist / K[0, 0],
            (v_mid - K[1, 2]) * dist / K[1, 1] - (_TOP_Y + _BOTTOM_Y) / 2 * scale,
            dist,
        ]
    )
    return {
        "kp3d": kp @ R.T + t,
        "hand_rotation": {s: R @ r for s, r in rot.items()},
        "anchors": {k: v @ R.T + t for k, v in anchors.items()},
        "torso": torso @ R.T + t,
        "torso_normal": R[:, 2],
        "scale": scale,
    }


def add_body_capsules(rng: np.random.Generator, caps, body: dict, skin: np.ndarray, label: int) -> None:
    """Append head, hair, eyes, neck, torso slab and arm primitives of ``body`` to a render.Capsules."""
    kp, an, s = body["kp3d"], body["anchors"], body["scale"]
    shirt = rng.uniform(0.05, 0.95, 3)
    hair = rng.uniform(0.02, 0.45) * np.array([1.0, 0.8, 0.6]) * rng.uniform(0.6, 1.0, 3)
    sleeve = shirt if rng.random() < 0.6 else skin
    caps.add(an["hair_top"], an["hair_low"], 88 * s, 86 * s, hair, label)
    caps.add(an["head_top"], an["head_low"], 80 * s, 80 * s, skin, label)
    caps.add(an["nose_root"], kp[0], 11 * s, 13 * s, skin, label)
    caps.add(an["neck_top"], kp[1], 44 * s, 46 * s, skin, label)
    caps.add(an["eye_left"], an["eye_left"], 7 * s, 7 * s, np.full(3, 0.08), label)
    caps.add(an["eye_right"], an["eye_right"], 7 * s, 7 * s, np.full(3, 0.08), label)
    torso, ht = body["torso"], TORSO_HALF_THICKNESS * s
    caps.add(torso, np.roll(torso, -1, 0), ht, ht, shirt, label)
    for sign in (-1.0, 1.0):
        caps.add_polygon(torso + sign * ht * body["torso_normal"], shirt, label)
    caps.add(kp[2], kp[3], 58 * s, 58 * s, shirt, label)
    caps.add(kp[[2, 3]], kp[[4, 5]], 44 * s, 36 * s, shirt, label)
    caps.add(kp[[4, 5]], kp[[6, 7]], 35 * s, 26 * s, sleeve, label)
