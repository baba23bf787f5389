"""Capsule z-buffer renderer: tapered capsules and flat convex polygons -> RGB, depth and label mask.

Geometry is in the camera frame (mm; x right, y down, z forward), pinhole K (3, 3). Per primitive
only the pixels of its projected bounding box are evaluated: the capsules' depth test is one
numba-compiled loop (:func:`_capsule_zbuffer`), cv2 fills the polygons; visibility comes first,
normals and shading once for the covered pixels, vectorised with numpy. A capsule pixel's depth is
the axis depth minus the capsule's half-thickness there, its normal comes from the screen-space
offset to the axis; a polygon pixel's depth is the ray / plane intersection. Shading: Lambert + ambient + a Blinn specular term, one random light.
:func:`compose` gives per frame:

- RGB uint8 (H, W, 3), shaded primitives over a random background, slightly blurred + noise.
- depth uint16 mm (``uint16_mm``): the rendered surfaces, and behind them a random tilted
  background plane (wall) 0.2-2 m further away; 0 is reserved for invalid and never written here.
- mask uint8 (H, W): each pixel's primitive label, :data:`LABEL_BACKGROUND` where empty.
"""

from __future__ import annotations

import dataclasses
import functools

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
    (inf = empty), labels (H, W) uint8. See :func:`_render`."""
    covered, rgb_on, zbuf, lab = _render(caps, K, height, width, light, ambient)
    rgb = np.zeros((height * width, 3), np.float32)
    for ch in range(3):
        rgb[:, ch][covered] = rgb_on[ch]
    return rgb.reshape(height, width, 3), zbuf, lab


def _render(
    caps: Capsules, K: np.ndarray, height: int, width: int, light: np.ndarray, ambient: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Render capsules and polygons -> covered pixels (M,) flat indices in raster order, their shaded
    colour (3, M) float32 0..1, z-buffer (H, W) float32 mm (inf = empty), labels (H, W) uint8.

    The z-buffer takes the capsules in list order (:func:`_capsule_zbuffer`) and the polygons after
    them, each claiming the pixels of its box where it is strictly nearer (a tie keeps the earlier
    primitive) and recording only its index there; normals and shading follow once, for the covered
    pixels.
    """
    a, b, ra, rb, color, label = caps.arrays()
    n_caps = len(a)
    f = 0.5 * (K[0, 0] + K[1, 1])
    ok = (a[:, 2] > 1.0) & (b[:, 2] > 1.0)
    pa, pb = project(a, K).astype(np.float32), project(b, K).astype(np.float32)
    rpa = (f * ra / np.maximum(a[:, 2], 1.0)).astype(np.float32)
    rpb = (f * rb / np.maximum(b[:, 2], 1.0)).astype(np.float32)
    lo = np.maximum(np.floor(np.minimum(pa - rpa[:, None], pb - rpb[:, None])).astype(int), 0)
    hi = np.minimum(
        np.ceil(np.maximum(pa + rpa[:, None], pb + rpb[:, None])).astype(int) + 1, [width, height]
    )
    d = pb - pa
    l2 = (d * d).sum(1)
    sphere = l2 <= 1e-6  # t = 0 everywhere
    c = np.divide(d, l2[:, None], out=np.zeros_like(d), where=~sphere[:, None])
    params = np.array(
        [
            pa[:, 0],
            pa[:, 1],
            d[:, 0],
            d[:, 1],
            c[:, 0],
            c[:, 1],
            rpa,
            rpb - rpa,
            a[:, 2],
            b[:, 2] - a[:, 2],
            ra,
            rb - ra,
        ],
        np.float32,
    )
    keep = np.flatnonzero(ok & (hi > lo).all(1))
    zbuf = np.full((height, width), np.inf, np.float32)
    prim = np.full((height, width), -1, np.intp)  # primitive index, -1: empty
    _compiled_capsule_zbuffer()(keep, lo, hi, params, sphere, zbuf, prim)
    normals = np.zeros((n_caps + len(caps.polygons), 3))  # per primitive, polygons only (unit)
    for k, (verts, _, _) in enumerate(caps.polygons):
        _fill_polygon(verts, K, zbuf, prim, n_caps + k, normals[n_caps + k])
    y, x = np.nonzero(prim >= 0)  # covered pixels, raster order
    covered = y * width + x
    p = prim.take(covered)
    n = normals.astype(np.float32).take(p, 0)
    on_cap = p < n_caps
    pc = p[on_cap]
    pp = params[:8].take(pc, 1)
    X, Y = x[on_cap].astype(np.float32) - pp[0], y[on_cap].astype(np.float32) - pp[1]
    _, ex, ey, r, _, hz = _axis_offsets(X, Y, pp, sphere[pc])
    for ch, v in enumerate((ex / r, ey / r, -hz)):
        n[:, ch][on_cap] = v
    half = light + np.array([0.0, 0.0, -1.0])
    half /= np.linalg.norm(half)
    shade = ambient + (1.0 - ambient) * np.maximum(n @ light.astype(np.float32), 0.0)
    spec = 0.12 * np.maximum(n @ half.astype(np.float32), 0.0) ** 16
    poly_color = np.reshape([poly[1] for poly in caps.polygons], (-1, 3))
    albedo = np.concatenate([color, poly_color]).T.astype(np.float32, order="C")  # (3, primitives)
    rgb_on = albedo.take(p, 1) * shade + spec
    lab = np.zeros(height * width, np.uint8)
    lab[covered] = np.concatenate([label, [poly[2] for poly in caps.polygons]]).astype(np.uint8).take(p)
    return covered, rgb_on, zbuf, lab.reshape(height, width)


def _axis_offsets(X: np.ndarray, Y: np.ndarray, p: np.ndarray, sphere: np.ndarray) -> tuple[np.ndarray, ...]:
    """A pixel's place relative to its capsule -> t, ex, ey, r, q, hz, float32 of the broadcast shape.

    X, Y: pixel minus axis start px; p (>= 8, ...) per-capsule parameters, rows as in
    :func:`_capsule_zbuffer`; sphere: True where t is 0. t in [0, 1]: the closest axis point (0 at a); ex, ey: offset from it,
    px; r: radius there, px; q = 1 - |e|^2 / r^2 (> 0 on the capsule); hz = sqrt(max(q, 0)), the
    normal's component towards the camera.
    """
    t = X * p[4] + Y * p[5]
    np.maximum(t, 0.0, out=t)
    np.minimum(t, 1.0, out=t)
    if sphere.any():
        np.copyto(t, 0.0, where=sphere)
    ex = X - t * p[2]
    ey = Y - t * p[3]
    r = t * p[7]
    r += p[6]
    q = ex * ex
    q += ey * ey
    q /= r * r
    np.subtract(1.0, q, out=q)
    hz = np.sqrt(np.maximum(q, 0.0))
    return t, ex, ey, r, q, hz


@functools.cache
def _compiled_capsule_zbuffer():
    """:func:`_capsule_zbuffer` compiled by numba (on first use, so importing this module stays
    cheap; the machine code is cached beside the module for later processes)."""
    import numba

    return numba.njit(cache=True, nogil=True)(_capsule_zbuffer)


def _capsule_zbuffer(keep, lo, hi, params, sphere, zbuf, prim) -> None:
    """z-buffer the capsules ``keep`` (indices, list order) into zbuf (H, W) float32 mm and prim
    (H, W) intp in place: over each capsule's box [lo, hi) px, where its near-surface depth is
    strictly less than zbuf, write the depth and the capsule's index (a tie keeps the earlier one).

    params (12, n) float32 per capsule: axis start px (u, v), axis px (du, dv), axis / |axis|^2
    (u, v; 0 for a sphere), radius px at a and its change to b, depth mm at a and its change,
    radius mm at a and its change; sphere (n,) bool (t = 0 everywhere). The depth is the axis
    depth at the closest axis point t minus the capsule's half-thickness there,
    ``z(t) - R(t) sqrt(1 - |e|^2 / r(t)^2)``, evaluated in float32 in the order
    :func:`_axis_offsets` uses, so it matches the normals computed from it.
    """
    zero, one = np.float32(0.0), np.float32(1.0)
    for i in keep:
        u0, v0, du, dv, cu, cv = params[0, i], params[1, i], params[2, i], params[3, i], params[4, i], params[5, i]
        r0, dr, z0, dz, big_r0, big_dr = (params[6, i], params[7, i], params[8, i], params[9, i],
                                          params[10, i], params[11, i])
        for y in range(lo[i, 1], hi[i, 1]):
            yy = np.float32(y) - v0
            for x in range(lo[i, 0], hi[i, 0]):
                xx = np.float32(x) - u0
                t = xx * cu + yy * cv
                t = min(max(t, zero), one)
                if sphere[i]:
                    t = zero
                ex = xx - t * du
                ey = yy - t * dv
                r = t * dr + r0
                q = one - (ex * ex + ey * ey) / (r * r)
                if q <= zero:
                    continue  # off the capsule (a NaN q gives a NaN depth below: not drawn either)
                z = t * dz + z0 - (t * big_dr + big_r0) * np.sqrt(q)
                if z < zbuf[y, x]:
                    zbuf[y, x] = z
                    prim[y, x] = i


def _fill_polygon(
    verts: np.ndarray, K: np.ndarray, zbuf: np.ndarray, prim: np.ndarray, prim_id: int, normal_out: np.ndarray
) -> None:
    """z-buffer one flat convex polygon (m, 3) in place: where it is nearer, set zbuf and write prim_id
    to prim (H, W); its unit normal goes to normal_out (3,). Depth: ray / plane intersection."""
    if (verts[:, 2] <= 1.0).any():
        return
    height, width = zbuf.shape
    uv = project(verts, K)
    x0, y0 = np.maximum(np.floor(uv.min(0)).astype(int), 0)
    x1, y1 = np.minimum(np.ceil(uv.max(0)).astype(int) + 1, [width, height])
    if x0 >= x1 or y0 >= y1:
        return
    e1, e2 = verts[1] - verts[0], verts[2] - verts[0]
    nrm = e1[[1, 2, 0]] * e2[[2, 0, 1]] - e1[[2, 0, 1]] * e2[[1, 2, 0]]  # cross product
    nrm /= np.linalg.norm(nrm)
    if nrm @ verts[0] > 0:  # face the camera
        nrm = -nrm
    normal_out[:] = nrm
    inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(inside, np.rint((uv - [x0, y0]) * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    rx = ((np.arange(x0, x1) - K[0, 2]) / K[0, 0])[None, :]
    ry = ((np.arange(y0, y1) - K[1, 2]) / K[1, 1])[:, None]
    denom = nrm[0] * rx + nrm[1] * ry + nrm[2]
    z = (nrm @ verts[0] / np.where(np.abs(denom) > 1e-9, denom, 1e-9)).astype(np.float32)
    zsub = zbuf[y0:y1, x0:x1]
    upd = (inside > 0) & (z > 1.0) & (z < zsub)
    zsub[upd] = z[upd]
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
    covered, fg, zbuf, mask = _render(caps, K, height, width, light, ambient=rng.uniform(0.25, 0.5))
    gain = rng.uniform(0.85, 1.2)
    shown = mask.take(covered) > 0  # pixels of a primitive labelled background keep the background
    if not shown.all():
        covered, fg = covered[shown], fg[:, shown]
    if covered.size:
        fg8 = cv2.convertScaleAbs(fg, alpha=255.0 * gain)  # saturating cast to uint8
        for ch in range(3):
            bg.reshape(-1, 3)[:, ch][covered] = fg8[ch]
    on = mask > 0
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
