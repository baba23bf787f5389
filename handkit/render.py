"""Capsule z-buffer renderer: tapered capsules and flat convex polygons -> RGB, depth and label mask.

Geometry is in the camera frame (mm; x right, y down, z forward), pinhole K (3, 3). Per primitive
only the pixels of its projected bounding box are evaluated, vectorised with numpy (cv2 fills the
polygons). A capsule pixel's depth is the axis depth minus the capsule's half-thickness there, its
normal comes from the screen-space offset to the axis; a polygon pixel's depth is the ray / plane
intersection. Shading: Lambert + ambient + a Blinn specular term, one random light.
:func:`compose` gives per frame:

- RGB uint8 (H, W, 3), shaded primitives over a random background, slightly blurred + noise.
- depth uint16 mm (``uint16_mm``): the rendered surfaces, and behind them a random tilted
  background plane (wall) 0.2-2 m further away; 0 is reserved for invalid and never written here.
- mask uint8 (H, W): each pixel's primitive label, :data:`LABEL_BACKGROUND` where empty.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

#: Mask labels: background, body (forearm stub, head, torso, arms), left hand, right hand.
LABEL_BACKGROUND, LABEL_BODY, LABEL_LEFT, LABEL_RIGHT = 0, 1, 2, 3
SIDE_LABELS = {"left": LABEL_LEFT, "right": LABEL_RIGHT}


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


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 3) camera-frame mm -> (..., 2) px, u = fx x / z + cx."""
    z = points[..., 2]
    return np.stack([K[0, 0] * points[..., 0] / z + K[0, 2], K[1, 1] * points[..., 1] / z + K[1, 2]], -1)


def random_light(rng: np.random.Generator) -> np.ndarray:
    """(3,) unit vector from the surface towards the light, from the camera's half-space."""
    v = np.array([rng.uniform(-0.9, 0.9), rng.uniform(-0.9, 0.6), -1.0])
    return v / np.linalg.norm(v)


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


def mask_box(mask: np.ndarray, label: int) -> np.ndarray | None:
    """Tight (4,) float32 box x0 y0 x1 y1 of the label's pixels (pixel edges, within [0, W] x [0, H])."""
    m = mask == label
    cols, rows = np.flatnonzero(m.any(0)), np.flatnonzero(m.any(1))
    if cols.size == 0:
        return None
    h, w = mask.shape
    box = np.array([cols[0] - 0.5, rows[0] - 0.5, cols[-1] + 0.5, rows[-1] + 0.5])
    return np.clip(box, 0, [w, h, w, h]).astype(np.float32)
