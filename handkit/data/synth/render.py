"""The two synthetic frame compositions: a hand crop with a forearm stub, and an upper body with two hands.

Two renderers draw them (``renderer``), with the same poses, cameras and labels:

- ``"capsule"``: the capsule renderer (:mod:`handkit.render`), fast and exact, flat backgrounds;
- ``"mesh"``: the skinned hand surface (:mod:`handkit.hand.mesh`) through the triangle renderer
  (:mod:`handkit.render_mesh`), randomised skin, one to three lights with shadows, textured and
  cluttered backgrounds and a camera pipeline (:mod:`handkit.data.synth.appearance`); the body of
  a scene stays capsules.

Frames are in the camera frame (mm) and labelled per hand: kp3d (21, 3) mm, kp2d (21, 2) px, joint
visibility states, mask box. Mask labels: 0 background, 1 body (forearm in crops; head/torso/arms
in scenes), 2 left hand, 3 right hand.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from handkit import render_mesh
from handkit.data.synth import appearance, materials
from handkit.data.synth import body as body_model
from handkit.hand.gestures import sample_articulation
from handkit.hand.kinematics import FINGER_CHAINS, SCALE_RANGE, forward_kinematics
from handkit.hand.mesh import REGION_FOREARM, hand_template, pose_mesh
from handkit.hand.shape import FOREARM_STUB, JOINT_RADII, PART_NAIL, WRIST_RADIUS, hand_capsules, palm_faces
from handkit.render import (
    LABEL_BACKGROUND,
    LABEL_BODY,
    LABEL_LEFT,
    LABEL_RIGHT,
    SIDE_LABELS,
    Capsules,
    background_depth,
    compose,
    mask_box,
    project,
    rasterize,
)
from handkit.rotations import quat_to_rotmat, rot_z

#: The renderers a frame can be drawn with (see the module docstring).
RENDERERS = ("capsule", "mesh")

#: Depth slack (mm) of the visibility test: a joint is visible when the z-buffer at its pixel lies
#: between the joint's depth minus its tissue radius minus this and the joint's depth plus this.
VISIBILITY_TOL_MM = 6.0

#: Base skin tones (RGB 0..1), light to dark.
SKIN_TONES = (
    np.array(
        [
            [255, 224, 196],
            [241, 194, 167],
            [224, 172, 138],
            [205, 150, 115],
            [180, 120, 88],
            [145, 95, 65],
            [105, 68, 45],
            [80, 52, 35],
        ]
    )
    / 255.0
)


@dataclasses.dataclass
class Hand:
    """One rendered hand: side, gesture, kp3d (21, 3) mm, kp2d (21, 2) px, kp2d_state (21,), box xyxy."""

    side: str
    gesture: str
    kp3d: np.ndarray
    kp2d: np.ndarray
    kp2d_state: np.ndarray
    box: np.ndarray


@dataclasses.dataclass
class Frame:
    """One rendered image with its labels; ``body`` holds kp3d (10, 3), kp2d (10, 2), kp2d_state (10,)."""

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    hands: list[Hand]
    body: dict[str, np.ndarray] | None


def random_intrinsics(
    rng: np.random.Generator, width: int, height: int, focal_range: tuple[float, float]
) -> np.ndarray:
    """(3, 3) pinhole K: fx = width * U(focal_range), fy within 2 %, principal point within 3 % of centre."""
    fx = width * rng.uniform(*focal_range)
    fy = fx * rng.uniform(0.98, 1.02)
    cx = (width - 1) / 2 + rng.uniform(-0.03, 0.03) * width
    cy = (height - 1) / 2 + rng.uniform(-0.03, 0.03) * height
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly distributed (3, 3) rotation (from a random unit quaternion)."""
    return quat_to_rotmat(rng.normal(size=4))


def skin_color(rng: np.random.Generator) -> np.ndarray:
    """(3,) RGB albedo in 0..1: a base tone with a small per-channel jitter."""
    tone = SKIN_TONES[rng.integers(len(SKIN_TONES))]
    return np.clip(tone * rng.uniform(0.92, 1.05) + rng.normal(0, 0.02, 3), 0.05, 1.0)


def joint_states(
    kp2d: np.ndarray,
    z: np.ndarray,
    radius: np.ndarray,
    zbuf: np.ndarray,
    mask: np.ndarray,
    labels: tuple[int, ...],
) -> np.ndarray:
    """(J,) uint8: 2 if the joint's pixel shows one of ``labels`` at the joint's surface depth, else 1.

    Surface depth: within [z - radius - tol, z + tol] mm, radius (J,) the tissue around the joint.
    """
    h, w = mask.shape
    ij = np.rint(kp2d).astype(int)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    x, y = np.clip(ij[:, 0], 0, w - 1), np.clip(ij[:, 1], 0, h - 1)
    zb = zbuf[y, x]
    visible = (
        inside
        & np.isin(mask[y, x], labels)
        & (zb >= z - radius - VISIBILITY_TOL_MM)
        & (zb <= z + VISIBILITY_TOL_MM)
    )
    return np.where(visible, 2, 1).astype(np.uint8)


def joint_radii(scale: float) -> np.ndarray:
    """(21,) tissue radius around each joint, mm, canonical order."""
    r = np.empty(21)
    r[0] = WRIST_RADIUS * scale
    r[FINGER_CHAINS.reshape(-1)] = JOINT_RADII.reshape(-1) * scale
    return r


def posed_hand(
    rng: np.random.Generator, side: str, scale: float, detail: bool = True, gesture: str | None = None
) -> tuple[str, np.ndarray, tuple, np.ndarray]:
    """A hand in its own frame holding ``gesture`` (None: a uniformly drawn preset) with random
    articulation noise -> (gesture, joints (21, 3), (capsules, palm faces), angles (5, 4) deg)."""
    gesture, angles = sample_articulation(rng, gesture)
    joints, frames = forward_kinematics(angles, scale, side)
    return (
        gesture,
        joints,
        (hand_capsules(joints, frames, scale, side, detail), palm_faces(scale, side)),
        angles,
    )


@dataclasses.dataclass
class MeshHand:
    """One skinned hand placed in the camera frame: vertices (V, 3) mm, normals (V, 3), faces (F, 3),
    linear albedo (V, 3), mask label per vertex (V,) uint8 (the forearm: :data:`LABEL_BODY`)."""

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    albedo: np.ndarray
    label: np.ndarray


def mesh_hand(
    rng: np.random.Generator, angles: np.ndarray, scale: float, side: str, R: np.ndarray, t: np.ndarray,
    skin: np.ndarray, sleeve: np.ndarray | None,
) -> MeshHand:
    """Skin the template to ``angles`` at ``scale``, place it (camera = R hand + t), colour it."""
    template = hand_template()
    v, n, faces = pose_mesh(template, angles, scale, side)
    label = np.where(template.region == REGION_FOREARM, LABEL_BODY, SIDE_LABELS[side]).astype(np.uint8)
    albedo = materials.skin_albedo(rng, template, skin, sleeve)
    return MeshHand(v @ R.T + t, n @ R.T, faces, albedo, label)


def compose_mesh(
    rng: np.random.Generator, hands: list[MeshHand], body: Capsules | None, K: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Render skinned hands (and a capsule body) over a textured background -> rgb uint8, depth
    uint16 mm, mask uint8, z-buffer float32 mm (inf = empty), as :func:`handkit.render.compose`.

    The hands are shaded by :func:`handkit.render_mesh.shade_skin` under random lights, the first
    casting shadows; exposure follows the hands' median brightness; the camera pipeline of
    :func:`handkit.data.synth.appearance.camera_effects` is applied last (it moves no pixel).
    """
    offsets = np.cumsum([0] + [len(h.vertices) for h in hands])
    verts = np.concatenate([h.vertices for h in hands])
    faces = np.concatenate([h.faces + o for h, o in zip(hands, offsets)]).astype(np.int32)
    normals = np.concatenate([h.normals for h in hands])
    albedo = np.concatenate([h.albedo for h in hands])
    vlabel = np.concatenate([h.label for h in hands])
    light = materials.random_lighting(rng)
    zbuf, tri, bary = render_mesh.rasterize(verts, faces, K, height, width)
    mask = np.zeros((height, width), np.uint8)
    rgb_lin = np.zeros((height, width, 3), np.float32)
    if body is not None:
        body_rgb, body_z, body_mask = rasterize(body, K, height, width, light.directions[0], 0.35)
        nearer = body_z < zbuf
        zbuf = np.where(nearer, body_z, zbuf)
        tri[nearer] = -1
        mask[nearer] = body_mask[nearer]
        rgb_lin[nearer] = materials.to_linear(body_rgb[nearer])
    on = tri >= 0
    ys, xs = np.nonzero(on)
    corner = faces[tri[ys, xs]]  # (M, 3) vertex indices
    w = bary[ys, xs].astype(np.float64)[:, :, None]
    points = (verts[corner] * w).sum(1)
    nrm = (normals[corner] * w).sum(1)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-9)
    alb = (albedo[corner] * w).sum(1)
    mask[ys, xs] = vlabel[np.take_along_axis(corner, w[:, :, 0].argmax(1)[:, None], 1)[:, 0]]
    lit = render_mesh.shadow_factor(points, nrm, render_mesh.shadow_map(verts, faces, light.directions[0]))
    radiance = render_mesh.shade_skin(alb, nrm, points, light.directions, light.colors, light.ambient,
                                      light.shininess, light.specular, light.wrap, lit)
    rgb_lin[ys, xs] = radiance
    hand_px = np.isin(mask[ys, xs], (LABEL_LEFT, LABEL_RIGHT))
    level = np.median(radiance[hand_px].mean(1)) if hand_px.any() else 0.2
    exposure = materials.to_linear(np.array(rng.uniform(0.35, 0.65))) / max(float(level), 1e-4)
    fg = np.power(np.clip(rgb_lin * exposure, 0.0, 1.0), 1.0 / materials.GAMMA)
    rgb = appearance.background_texture(rng, height, width)
    appearance.add_distractors(rng, rgb)
    fg_on = mask != LABEL_BACKGROUND
    alpha = cv2.GaussianBlur(fg_on.astype(np.float32), (3, 3), 0.5)[..., None]  # soft silhouette edges
    alpha = np.where(fg_on[..., None], np.maximum(alpha, 0.5), alpha)
    fg8 = (fg * 255.0).astype(np.float32)
    fg8 = np.where(fg_on[..., None], fg8, cv2.dilate(fg8, np.ones((3, 3), np.uint8)))
    rgb = np.clip(alpha * fg8 + (1 - alpha) * rgb, 0, 255).astype(np.uint8)
    rgb = appearance.camera_effects(rng, rgb)
    fgz = zbuf[fg_on]
    depth = background_depth(rng, height, width, float(fgz.max()) if fgz.size else 500.0)
    np.copyto(depth, zbuf, where=fg_on)
    depth = np.minimum(np.rint(depth), 65535).astype(np.uint16)
    return rgb, depth, mask, zbuf


def _add_hand(
    caps: Capsules, geometry: tuple, R: np.ndarray, t: np.ndarray, skin: np.ndarray, label: int
) -> None:
    (a, b, ra, rb, part), faces = geometry
    nail = np.clip(skin * np.array([1.05, 0.9, 0.9]) + 0.12, 0, 1)
    color = np.where(part[:, None] == PART_NAIL, nail, skin)
    caps.add(a @ R.T + t, b @ R.T + t, ra, rb, color, label)
    for face in faces:
        caps.add_polygon(face @ R.T + t, skin, label)


def _finish_hand(
    side: str, gesture: str, kp3d: np.ndarray, scale: float, K: np.ndarray, zbuf: np.ndarray, mask: np.ndarray
) -> Hand | None:
    label = SIDE_LABELS[side]
    box = mask_box(mask, label)
    if box is None:
        return None
    kp2d = project(kp3d, K)
    state = joint_states(kp2d, kp3d[:, 2], joint_radii(scale), zbuf, mask, (label,))
    return Hand(side, gesture, kp3d, kp2d, state, box)


def tilted_rotation(rng: np.random.Generator, max_tilt_deg: float) -> np.ndarray:
    """(3, 3) rotation showing the palm or the back of the hand (50/50) to the camera, fingers up,
    tilted by at most ``max_tilt_deg`` about a random axis in the image plane and rolled in the
    image plane by at most the same angle."""
    base = np.diag([-1.0, 1.0, -1.0]) if rng.random() < 0.5 else np.eye(3)  # palm (+z_h) to -z_cam
    phi = rng.uniform(-np.pi, np.pi)
    roll = np.pi + rng.uniform(-1.0, 1.0) * np.deg2rad(max_tilt_deg)  # fingers up in the image (-y)
    tilt = np.deg2rad(max_tilt_deg) * np.sqrt(rng.random())
    k = np.array([[0.0, 0.0, np.sin(phi)], [0.0, 0.0, -np.cos(phi)], [-np.sin(phi), np.cos(phi), 0.0]])
    tilt_R = np.eye(3) + np.sin(tilt) * k + (1 - np.cos(tilt)) * (k @ k)  # Rodrigues, axis (cos, sin, 0)
    return rot_z(roll) @ tilt_R @ base


def _check_renderer(renderer: str) -> None:
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")


def render_crop(rng: np.random.Generator, size: int, max_tilt_deg: float | None = None,
                gesture: str | None = None, renderer: str = "capsule") -> Frame:
    """One right or left hand with a forearm stub, roughly filling a size x size crop.

    max_tilt_deg: None draws the hand's orientation uniformly over all rotations; a number limits
    it to palm / back views within that tilt (see :func:`tilted_rotation`). gesture: the preset
    held (None: drawn uniformly); articulation noise is added either way. renderer: one of
    :data:`RENDERERS`; the pose, camera and placement draws are the same for both.
    """
    _check_renderer(renderer)
    side = "left" if rng.random() < 0.5 else "right"
    scale = rng.uniform(*SCALE_RANGE)
    gesture, joints, geometry, angles = posed_hand(rng, side, scale, gesture=gesture)
    while True:  # avoid views straight down the forearm, which would hide the hand
        R = random_rotation(rng) if max_tilt_deg is None else tilted_rotation(rng, max_tilt_deg)
        if R[2, 1] < 0.4:  # forearm direction -y_h has camera z > -0.4
            break
    K = random_intrinsics(rng, size, size, (0.9, 1.8))
    pts = np.concatenate([joints, geometry[0][0], geometry[0][1]]) @ R.T
    lo, hi = pts.min(0) - 10 * scale, pts.max(0) + 10 * scale
    extent = max(hi[0] - lo[0], hi[1] - lo[1])
    z = K[0, 0] * extent / (size * rng.uniform(0.7, 0.95)) + (hi[2] - lo[2]) / 2
    centre = (lo + hi) / 2
    du, dv = rng.uniform(-0.06, 0.06, 2) * size
    t = np.array([du * z / K[0, 0] - centre[0], dv * z / K[1, 1] - centre[1], z - centre[2]])
    skin = skin_color(rng)
    if renderer == "mesh":
        sleeve = materials.cloth_color(rng) if rng.random() < 0.6 else None
        hand = mesh_hand(rng, angles, scale, side, R, t, skin, sleeve)
        rgb, depth, mask, zbuf = compose_mesh(rng, [hand], None, K, size, size)
    else:
        caps = Capsules()
        _add_hand(caps, geometry, R, t, skin, SIDE_LABELS[side])
        end, r0, r1 = FOREARM_STUB
        sleeve = rng.uniform(0.05, 0.95, 3) if rng.random() < 0.5 else skin
        caps.add(t, (end * scale) @ R.T + t, r0 * scale, r1 * scale, sleeve, LABEL_BODY)
        rgb, depth, mask, zbuf = compose(rng, caps, K, size, size)
    kp3d = joints @ R.T + t
    hand = _finish_hand(side, gesture, kp3d, scale, K, zbuf, mask)
    return Frame(rgb, depth, mask, K, [hand], None)


#: Mesh scenes: how often the camera zooms in on one hand (see :func:`zoom_intrinsics`).
SCENE_ZOOM_PROBABILITY = 0.4


def zoom_intrinsics(rng: np.random.Generator, K: np.ndarray, point: np.ndarray, size: int) -> np.ndarray:
    """(3, 3) K zoomed 1.3-4x (log-uniform) about camera-frame ``point`` (3,) mm, which then projects
    to a random pixel in the middle half of the image: close-ups of one hand, the other hand and the
    body cut by the frame, as in photographs taken near a hand."""
    zoom = float(np.exp(rng.uniform(np.log(1.3), np.log(4.0))))
    u = project(point, K)
    target = rng.uniform(0.25, 0.75, 2) * size
    Kz = K.copy()
    Kz[:2, :2] *= zoom
    Kz[:2, 2] = target - zoom * (u - K[:2, 2])
    return Kz


def render_scene(rng: np.random.Generator, size: int, max_tries: int = 20,
                 gestures: str | dict[str, str] | None = None, K: np.ndarray | None = None,
                 renderer: str = "capsule") -> Frame:
    """An upper body with both hands gesturing in a size x size image.

    Resampled until both wrists project inside the image and both hands show at least 30 mask
    pixels (scaled with the image area, at least 6). ``gestures``: the preset both hands hold, or
    one per side (``{"left": ..., "right": ...}``); None (or a side left out) draws it uniformly.
    ``K``: fixed (3, 3) intrinsics, px (a recording's camera); None draws them. Left at None, both
    give the same draws as before they existed. renderer: one of :data:`RENDERERS` (the mesh
    renderer skins the hands; the body stays capsules).
    """
    _check_renderer(renderer)
    per_side = gestures if isinstance(gestures, dict) else {"left": gestures, "right": gestures}
    fixed_K = None if K is None else np.asarray(K, np.float64)
    min_pixels = max(6, round(30 * (size / 256) ** 2))
    for _ in range(max_tries):
        K = random_intrinsics(rng, size, size, (0.8, 1.3)) if fixed_K is None else fixed_K
        body = body_model.sample_upper_body(rng, K, size, size)
        wrists = project(body["kp3d"][[body_model.WRIST_INDEX["left"], body_model.WRIST_INDEX["right"]]], K)
        if not ((wrists >= 0) & (wrists < size)).all():
            continue
        caps = Capsules()
        skin = skin_color(rng)
        body_model.add_body_capsules(rng, caps, body, skin, LABEL_BODY)
        posed, meshes = {}, []
        for side in ("left", "right"):
            scale = float(np.clip(body["scale"] * rng.uniform(0.92, 1.08), *SCALE_RANGE))
            R, wrist = body["hand_rotation"][side], body["kp3d"][body_model.WRIST_INDEX[side]]
            detail = K[0, 0] * 190.0 * scale / wrist[2] > 60  # nails only on hands > 60 px long
            gesture, joints, geometry, angles = posed_hand(rng, side, scale, detail, per_side.get(side))
            if renderer == "mesh":
                meshes.append(mesh_hand(rng, angles, scale, side, R, wrist, skin, None))
            else:
                _add_hand(caps, geometry, R, wrist, skin, SIDE_LABELS[side])
            posed[side] = (gesture, joints @ R.T + wrist, scale)
        focus = None
        if renderer == "mesh" and fixed_K is None and rng.random() < SCENE_ZOOM_PROBABILITY:
            focus = "left" if rng.random() < 0.5 else "right"
            K = zoom_intrinsics(rng, K, posed[focus][1].mean(0), size)
        if renderer == "mesh":
            rgb, depth, mask, zbuf = compose_mesh(rng, meshes, caps, K, size, size)
        else:
            rgb, depth, mask, zbuf = compose(rng, caps, K, size, size)
        hands = [_finish_hand(side, g, kp3d, s, K, zbuf, mask) for side, (g, kp3d, s) in posed.items()]
        if focus is None:
            ok = all(h is not None and (mask == SIDE_LABELS[h.side]).sum() >= min_pixels for h in hands)
        else:  # the zoomed-in hand must show; the other one is labelled if it shows at all
            hands = [h for h in hands if h is not None]
            ok = (mask == SIDE_LABELS[focus]).sum() >= min_pixels
        if ok:
            kp2d = project(body["kp3d"], K)
            state = joint_states(
                kp2d,
                body["kp3d"][:, 2],
                body_model.KEYPOINT_RADII * body["scale"],
                zbuf,
                mask,
                (LABEL_BODY, LABEL_LEFT, LABEL_RIGHT),
            )
            return Frame(
                rgb, depth, mask, K, hands, {"kp3d": body["kp3d"], "kp2d": kp2d, "kp2d_state": state}
            )
    raise RuntimeError(f"no scene with two visible hands in {max_tries} tries")
