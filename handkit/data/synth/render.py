"""Capsule z-buffer renderer and the two frame compositions (hand crops, upper-body scenes).

Geometry is tapered capsules (bones, limbs, head) plus flat convex polygons (the faces of the palm
and torso slabs) in the camera frame (mm; x right, y down, z forward), rasterised with a z-buffer:
per primitive only the pixels of its projected bounding box are evaluated, vectorised with numpy
(cv2 fills the polygons). A capsule pixel's depth is the axis depth minus the capsule's
half-thickness there, its normal comes from the screen-space offset to the axis; a polygon pixel's
depth is the ray / plane intersection. Shading: Lambert + ambient + a Blinn specular term, one
random light. Outputs per frame:

- RGB uint8 (H, W, 3), shaded skin/clothes over a random background, slightly blurred + noise.
- depth uint16 mm (``uint16_mm``): the rendered surfaces, and behind them a random tilted
  background plane (wall) 0.2-2 m further away; 0 is reserved for invalid and never written here.
- mask uint8: 0 background, 1 body (forearm stub in crops; head/torso/arms in scenes), 2 left hand,
  3 right hand.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from handkit.data.synth import body as body_model
from handkit.data.synth import hand_model as hm
from handkit.data.synth.gestures import sample_articulation

LABEL_BACKGROUND, LABEL_BODY, LABEL_LEFT, LABEL_RIGHT = 0, 1, 2, 3
SIDE_LABELS = {"left": LABEL_LEFT, "right": LABEL_RIGHT}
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
class Capsules:
    """Growing lists of tapered capsules and flat convex polygons (camera frame, mm), colour, mask label."""

    a: list = dataclasses.field(default_factory=list)
    b: list = dataclasses.field(default_factory=list)
    ra: list = dataclasses.field(default_factory=list)
    rb: list = dataclasses.field(default_factory=list)
    color: list = dataclasses.field(default_factory=list)
    label: list = dataclasses.field(default_factory=list)
    polygons: list = dataclasses.field(default_factory=list)

    def add(self, a, b, ra, rb, color, label) -> None:
        """Append n capsules: a, b (n, 3); ra, rb (n,); color (n, 3) or (3,) in 0..1; label int."""
        a = np.atleast_2d(a)
        n = len(a)
        self.a.append(a)
        self.b.append(np.atleast_2d(b))
        self.ra.append(np.broadcast_to(ra, (n,)))
        self.rb.append(np.broadcast_to(rb, (n,)))
        self.color.append(np.broadcast_to(color, (n, 3)))
        self.label.append(np.full(n, label, np.uint8))

    def add_polygon(self, vertices, color, label) -> None:
        """Append a flat convex polygon: vertices (m, 3), color (3,) in 0..1, label int."""
        self.polygons.append((np.asarray(vertices, np.float64), np.asarray(color, np.float32), label))

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(np.concatenate(x) for x in (self.a, self.b, self.ra, self.rb, self.color, self.label))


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


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 3) camera-frame mm -> (..., 2) px, u = fx x / z + cx."""
    z = points[..., 2]
    return np.stack([K[0, 0] * points[..., 0] / z + K[0, 2], K[1, 1] * points[..., 1] / z + K[1, 2]], -1)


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
    w, x, y, z = rng.normal(size=4)
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_light(rng: np.random.Generator) -> np.ndarray:
    """(3,) unit vector from the surface towards the light, from the camera's half-space."""
    v = np.array([rng.uniform(-0.9, 0.9), rng.uniform(-0.9, 0.6), -1.0])
    return v / np.linalg.norm(v)


def skin_color(rng: np.random.Generator) -> np.ndarray:
    """(3,) RGB albedo in 0..1: a base tone with a small per-channel jitter."""
    tone = SKIN_TONES[rng.integers(len(SKIN_TONES))]
    return np.clip(tone * rng.uniform(0.92, 1.05) + rng.normal(0, 0.02, 3), 0.05, 1.0)


def rasterize(
    caps: Capsules, K: np.ndarray, height: int, width: int, light: np.ndarray, ambient: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render capsules and polygons -> shaded colour (H, W, 3) float32 0..1, z-buffer (H, W) float32 mm
    (inf = empty), labels (H, W) uint8. Visibility first (z, normal, primitive id), shading once at the end.
    """
    a, b, ra, rb, color, label = caps.arrays()
    zbuf = np.full((height, width), np.inf, np.float32)
    normal = np.zeros((height, width, 3), np.float32)
    prim = np.full((height, width), -1, np.int32)
    f = 0.5 * (K[0, 0] + K[1, 1])
    ok = (a[:, 2] > 1.0) & (b[:, 2] > 1.0)
    pa, pb = project(a, K).astype(np.float32), project(b, K).astype(np.float32)
    rpa = (f * ra / np.maximum(a[:, 2], 1.0)).astype(np.float32)
    rpb = (f * rb / np.maximum(b[:, 2], 1.0)).astype(np.float32)
    lo = np.maximum(np.floor(np.minimum(pa - rpa[:, None], pb - rpb[:, None])).astype(int), 0)
    hi = np.minimum(
        np.ceil(np.maximum(pa + rpa[:, None], pb + rpb[:, None])).astype(int) + 1, [width, height]
    )
    d, dz, dr = pb - pa, (b[:, 2] - a[:, 2]).astype(np.float32), (rb - ra).astype(np.float32)
    l2 = (d * d).sum(1)
    za, ra32, drp = a[:, 2].astype(np.float32), ra.astype(np.float32), rpb - rpa
    for i in np.flatnonzero(ok & (lo[:, 0] < hi[:, 0]) & (lo[:, 1] < hi[:, 1])):
        (x0, y0), (x1, y1) = lo[i], hi[i]
        X = np.arange(x0, x1, dtype=np.float32)[None, :] - pa[i, 0]
        Y = np.arange(y0, y1, dtype=np.float32)[:, None] - pa[i, 1]
        dx, dy = d[i]
        if l2[i] > 1e-6:  # t: position of the closest axis point, 0 at a, 1 at b
            t = np.minimum(np.maximum((X * (dx / l2[i]) + Y * (dy / l2[i])), 0.0), 1.0)
        else:
            t = np.zeros((y1 - y0, x1 - x0), np.float32)
        ex, ey = X - t * dx, Y - t * dy
        r = rpa[i] + t * drp[i]
        q = 1.0 - (ex * ex + ey * ey) / (r * r)
        h = np.sqrt(np.maximum(q, 0.0))  # normal's component towards the camera
        z = za[i] + t * dz[i] - (ra32[i] + t * dr[i]) * h
        zsub = zbuf[y0:y1, x0:x1]
        upd = (q > 0) & (z < zsub)
        if not upd.any():
            continue
        np.copyto(zsub, z, where=upd)
        nsub = normal[y0:y1, x0:x1]
        np.copyto(nsub[..., 0], ex / r, where=upd)
        np.copyto(nsub[..., 1], ey / r, where=upd)
        np.copyto(nsub[..., 2], -h, where=upd)
        np.copyto(prim[y0:y1, x0:x1], i, where=upd)
    colors, labels = [color.astype(np.float32)], [label]
    for k, (verts, col, lbl) in enumerate(caps.polygons):
        _fill_polygon(verts, len(a) + k, K, zbuf, normal, prim)
        colors.append(col[None])
        labels.append(np.array([lbl], np.uint8))
    rgb = np.zeros((height, width, 3), np.float32)
    lab = np.zeros((height, width), np.uint8)
    on = prim >= 0
    ids, n = prim[on], normal[on]
    half = light + np.array([0.0, 0.0, -1.0])
    half /= np.linalg.norm(half)
    shade = ambient + (1.0 - ambient) * np.maximum(n @ light.astype(np.float32), 0.0)
    spec = 0.12 * np.maximum(n @ half.astype(np.float32), 0.0) ** 16
    rgb[on] = shade[:, None] * np.concatenate(colors)[ids] + spec[:, None]
    lab[on] = np.concatenate(labels)[ids]
    return rgb, zbuf, lab


def _fill_polygon(
    verts: np.ndarray, prim_id: int, K: np.ndarray, zbuf: np.ndarray, normal: np.ndarray, prim: np.ndarray
) -> None:
    """z-buffer one flat convex polygon (m, 3) in place; depth from the ray / plane intersection."""
    if (verts[:, 2] <= 1.0).any():
        return
    height, width = zbuf.shape
    uv = project(verts, K)
    x0, y0 = np.maximum(np.floor(uv.min(0)).astype(int), 0)
    x1, y1 = np.minimum(np.ceil(uv.max(0)).astype(int) + 1, [width, height])
    if x0 >= x1 or y0 >= y1:
        return
    nrm = np.cross(verts[1] - verts[0], verts[2] - verts[0])
    nrm /= np.linalg.norm(nrm)
    if nrm @ verts[0] > 0:  # face the camera
        nrm = -nrm
    inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(inside, np.rint((uv - [x0, y0]) * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    rx = ((np.arange(x0, x1) - K[0, 2]) / K[0, 0])[None, :]
    ry = ((np.arange(y0, y1) - K[1, 2]) / K[1, 1])[:, None]
    denom = nrm[0] * rx + nrm[1] * ry + nrm[2]
    z = (nrm @ verts[0] / np.where(np.abs(denom) > 1e-9, denom, 1e-9)).astype(np.float32)
    zsub = zbuf[y0:y1, x0:x1]
    upd = (inside > 0) & (z > 1.0) & (z < zsub)
    zsub[upd] = z[upd]
    normal[y0:y1, x0:x1][upd] = nrm
    prim[y0:y1, x0:x1][upd] = prim_id


def background(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Random (H, W, 3) uint8 background: a colour gradient, smooth noise, and random shapes."""
    cells = int(rng.integers(2, 12))
    c0, c1 = rng.uniform(0, 255, 3), rng.uniform(0, 255, 3)
    ang = rng.uniform(0, 2 * np.pi)
    g = np.linspace(0.0, 1.0, cells)
    u = g[None, :] * np.cos(ang) + g[:, None] * np.sin(ang)
    u = (u - u.min()) / max(u.max() - u.min(), 1e-6)
    low = c0 + u[..., None] * (c1 - c0) + rng.uniform(-1, 1, (cells, cells, 3)) * rng.uniform(10, 60)
    low = np.clip(low, 0, 255).astype(np.uint8)
    img = cv2.resize(low, (width, height), interpolation=cv2.INTER_LINEAR)
    for _ in range(int(rng.integers(0, 7))):
        col = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        s = int(rng.integers(width // 16, width // 3))
        kind = rng.integers(3)
        if kind == 0:
            cv2.circle(img, (x, y), s // 2, col, -1, cv2.LINE_AA)
        elif kind == 1:
            cv2.rectangle(img, (x, y), (x + s, y + int(rng.integers(width // 16, width // 3))), col, -1)
        else:
            cv2.line(
                img,
                (x, y),
                (int(rng.integers(0, width)), int(rng.integers(0, height))),
                col,
                int(rng.integers(2, 12)),
                cv2.LINE_AA,
            )
    return img


def background_depth(rng: np.random.Generator, height: int, width: int, near_mm: float) -> np.ndarray:
    """(H, W) float32 mm tilted plane, everywhere beyond ``near_mm`` + 200 mm."""
    d0 = near_mm + rng.uniform(200, 2000)
    gu, gv = rng.uniform(-1.0, 1.0, 2)
    u = np.arange(width, dtype=np.float32)[None, :] - width / 2
    v = np.arange(height, dtype=np.float32)[:, None] - height / 2
    plane = d0 + gu * u + gv * v
    return plane - min(0.0, float(plane.min()) - near_mm - 200)


def compose(
    rng: np.random.Generator, caps: Capsules, K: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rasterise over a random background -> rgb uint8, depth uint16 mm, mask uint8, z-buffer float32."""
    bg = background(rng, height, width)
    light = random_light(rng)
    fg, zbuf, mask = rasterize(caps, K, height, width, light, ambient=rng.uniform(0.25, 0.5))
    gain = rng.uniform(0.85, 1.2)
    fg8 = cv2.convertScaleAbs(fg, alpha=255.0 * gain)  # saturating cast to uint8
    on = mask > 0
    np.copyto(bg, fg8, where=on[..., None])
    rgb = cv2.GaussianBlur(bg, (3, 3), rng.uniform(0.3, 0.9))
    amp = int(rng.integers(1, 6))
    noise = rng.integers(0, 2 * amp + 1, rgb.shape, dtype=np.uint8)
    rgb = cv2.subtract(cv2.add(rgb, noise), amp)  # uniform noise in [-amp, amp], saturating
    fgz = zbuf[on]
    depth = background_depth(rng, height, width, float(fgz.max()) if fgz.size else 500.0)
    np.copyto(depth, zbuf, where=on)
    depth = np.minimum(np.rint(depth), 65535).astype(np.uint16)
    return rgb, depth, mask, zbuf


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


def mask_box(mask: np.ndarray, label: int) -> np.ndarray | None:
    """Tight (4,) float32 box x0 y0 x1 y1 of the label's pixels (pixel edges, within [0, W] x [0, H])."""
    m = mask == label
    cols, rows = np.flatnonzero(m.any(0)), np.flatnonzero(m.any(1))
    if cols.size == 0:
        return None
    h, w = mask.shape
    box = np.array([cols[0] - 0.5, rows[0] - 0.5, cols[-1] + 0.5, rows[-1] + 0.5])
    return np.clip(box, 0, [w, h, w, h]).astype(np.float32)


def joint_radii(scale: float) -> np.ndarray:
    """(21,) tissue radius around each joint, mm, canonical order."""
    r = np.empty(21)
    r[0] = hm.WRIST_RADIUS * scale
    r[hm.FINGER_CHAINS.reshape(-1)] = hm.JOINT_RADII.reshape(-1) * scale
    return r


def posed_hand(
    rng: np.random.Generator, side: str, scale: float, detail: bool = True
) -> tuple[str, np.ndarray, tuple]:
    """Random gesture of a hand in its own frame -> (gesture, joints (21, 3), (capsules, palm faces))."""
    gesture, angles = sample_articulation(rng)
    joints, frames = hm.forward_kinematics(angles, scale, side)
    return (
        gesture,
        joints,
        (hm.hand_capsules(joints, frames, scale, side, detail), hm.palm_faces(scale, side)),
    )


def _add_hand(
    caps: Capsules, geometry: tuple, R: np.ndarray, t: np.ndarray, skin: np.ndarray, label: int
) -> None:
    (a, b, ra, rb, part), faces = geometry
    nail = np.clip(skin * np.array([1.05, 0.9, 0.9]) + 0.12, 0, 1)
    color = np.where(part[:, None] == hm.PART_NAIL, nail, skin)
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
    c, s = np.cos(roll), np.sin(roll)
    roll_R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return roll_R @ tilt_R @ base


def render_crop(rng: np.random.Generator, size: int, max_tilt_deg: float | None = None) -> Frame:
    """One right or left hand with a forearm stub, roughly filling a size x size crop.

    max_tilt_deg: None draws the hand's orientation uniformly over all rotations; a number limits
    it to palm / back views within that tilt (see :func:`tilted_rotation`).
    """
    side = "left" if rng.random() < 0.5 else "right"
    scale = rng.uniform(*hm.SCALE_RANGE)
    gesture, joints, geometry = posed_hand(rng, side, scale)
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
    caps = Capsules()
    _add_hand(caps, geometry, R, t, skin, SIDE_LABELS[side])
    end, r0, r1 = hm.FOREARM_STUB
    sleeve = rng.uniform(0.05, 0.95, 3) if rng.random() < 0.5 else skin
    caps.add(t, (end * scale) @ R.T + t, r0 * scale, r1 * scale, sleeve, LABEL_BODY)
    rgb, depth, mask, zbuf = compose(rng, caps, K, size, size)
    kp3d = joints @ R.T + t
    hand = _finish_hand(side, gesture, kp3d, scale, K, zbuf, mask)
    return Frame(rgb, depth, mask, K, [hand], None)


def render_scene(rng: np.random.Generator, size: int, max_tries: int = 20) -> Frame:
    """An upper body with both hands gesturing in a size x size image.

    Resampled until both wrists project inside the image and both hands show at least 30 mask
    pixels (scaled with the image area, at least 6).
    """
    min_pixels = max(6, round(30 * (size / 256) ** 2))
    for _ in range(max_tries):
        K = random_intrinsics(rng, size, size, (0.8, 1.3))
        body = body_model.sample_upper_body(rng, K, size, size)
        wrists = project(body["kp3d"][[body_model.WRIST_INDEX["left"], body_model.WRIST_INDEX["right"]]], K)
        if not ((wrists >= 0) & (wrists < size)).all():
            continue
        caps = Capsules()
        skin = skin_color(rng)
        body_model.add_body_capsules(rng, caps, body, skin, LABEL_BODY)
        posed = {}
        for side in ("left", "right"):
            scale = float(np.clip(body["scale"] * rng.uniform(0.92, 1.08), *hm.SCALE_RANGE))
            R, wrist = body["hand_rotation"][side], body["kp3d"][body_model.WRIST_INDEX[side]]
            detail = K[0, 0] * 190.0 * scale / wrist[2] > 60  # nails only on hands > 60 px long
            gesture, joints, geometry = posed_hand(rng, side, scale, detail)
            _add_hand(caps, geometry, R, wrist, skin, SIDE_LABELS[side])
            posed[side] = (gesture, joints @ R.T + wrist, scale)
        rgb, depth, mask, zbuf = compose(rng, caps, K, size, size)
        hands = [_finish_hand(side, g, kp3d, s, K, zbuf, mask) for side, (g, kp3d, s) in posed.items()]
        if all(h is not None and (mask == SIDE_LABELS[h.side]).sum() >= min_pixels for h in hands):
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
