"""Realistic image statistics for synthetic frames: procedural backgrounds, clutter, a camera pipeline.

One frame, in this order (all images uint8 (H, W, 3) RGB, every random draw from the Generator)::

    bg = background_texture(rng, h, w)   # a procedural indoor-like surface
    add_distractors(rng, bg)             # clutter painted onto the background, in place
    ...                                  # composite the rendered foreground over bg -> rgb
    rgb = camera_effects(rng, rgb)       # white balance, exposure, tone, blur, noise, JPEG

Nothing here moves pixels geometrically (no resize, shift or warp of the frame), so 2D labels stay
exact; blurs use kernels symmetric about their centre. Pure numpy + OpenCV, deterministic given
the Generator (OpenCV's own RNG is never used).
"""

from __future__ import annotations

import cv2
import numpy as np

#: Background families, in the order :func:`background_texture` draws them.
FAMILIES = ("dead_leaves", "fractal", "pattern", "shapes")


def _hsv_to_rgb(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n,) hue / saturation / value in 0..1 -> (n, 3) float32 RGB 0..255."""
    k = (np.array([5.0, 3.0, 1.0]) + h[:, None] * 6.0) % 6.0
    rgb = v[:, None] - v[:, None] * s[:, None] * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    return (rgb * 255.0).astype(np.float32)


def _colours(rng: np.random.Generator, n: int, vivid: float = 0.07) -> np.ndarray:
    """(n, 3) float32 RGB 0..255 of indoor materials: mostly greyish / wood / wall tones, some vivid."""
    kind = rng.random(n)
    h, s, v = rng.random(n), 0.3 * rng.beta(1.2, 3.0, n), rng.uniform(0.1, 0.95, n)
    wood = kind < 0.3
    h[wood], s[wood], v[wood] = (
        rng.uniform(0.03, 0.12, n)[wood],
        rng.uniform(0.25, 0.65, n)[wood],
        rng.uniform(0.2, 0.8, n)[wood],
    )
    wall = (kind >= 0.3) & (kind < 0.5)
    s[wall], v[wall] = s[wall] * 0.5, rng.uniform(0.6, 0.95, n)[wall]
    bright = kind >= 1.0 - vivid
    s[bright], v[bright] = rng.uniform(0.5, 0.95, n)[bright], rng.uniform(0.4, 1.0, n)[bright]
    return _hsv_to_rgb(h, s, v)


def _related(rng: np.random.Generator, k: int) -> np.ndarray:
    """(k, 3) float32 RGB 0..255: shades of one material colour (two times in three) or k unrelated colours."""
    if rng.random() < 1 / 3:
        return _colours(rng, k)
    shades = _colours(rng, 1) * rng.uniform(0.5, 1.3, (k, 1)) + rng.normal(0, 10, (k, 3))
    return np.clip(shades, 0, 255).astype(np.float32)


def _skin_like(rng: np.random.Generator) -> np.ndarray:
    """(3,) float32 RGB 0..255 in the range of human skin tones (distractors the detector must reject)."""
    return _hsv_to_rgb(rng.uniform(0.02, 0.09, 1), rng.uniform(0.2, 0.6, 1), rng.uniform(0.3, 1.0, 1))[0]


def _noise(rng: np.random.Generator, h: int, w: int, beta: float, coarsest: int = 2) -> np.ndarray:
    """(H, W) float32 0..1 fractal noise, power spectrum ~ 1/f**beta: bicubic-upsampled random grids,
    one per octave from ``coarsest`` cells across the longer side down to 2 px cells."""
    out = np.zeros((h, w), np.float32)
    g, side = coarsest, max(h, w)
    while g <= side // 2:
        grid = rng.standard_normal((max(2, g * h // side), max(2, g * w // side)), dtype=np.float32)
        out += cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC) * np.float32(g ** (-beta / 2))
        g *= 2
    lo, hi = float(out.min()), float(out.max())
    return (out - lo) * np.float32(1.0 / max(hi - lo, 1e-6))


def _palette_map(field: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """(H, W) float 0..1 through a piecewise-linear palette (k, 3) RGB 0..255 -> uint8 (H, W, 3)."""
    lut = np.stack(
        [np.interp(np.linspace(0, 1, 256), np.linspace(0, 1, len(colours)), c) for c in colours.T], -1
    )
    idx = cv2.convertScaleAbs(field, alpha=255.0)
    return cv2.LUT(cv2.merge([idx, idx, idx]), np.clip(lut, 0, 255).astype(np.uint8).reshape(1, 256, 3))


def _dead_leaves(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Occluding discs / ellipses / rectangles, radii ~ r**-3 (scale invariant), drawn back to front."""
    side = max(h, w)
    palette = np.concatenate([_related(rng, 3), _colours(rng, int(rng.integers(1, 4)))])
    img = np.empty((h, w, 3), np.uint8)
    img[:] = palette[0].astype(np.uint8)
    n = int(rng.integers(25, 80))
    rmin, rmax = side * rng.uniform(0.03, 0.08), side * rng.uniform(0.3, 0.7)
    r = (rmin**-2 - rng.random(n) * (rmin**-2 - rmax**-2)) ** -0.5  # inverse CDF of p(r) ~ r**-3
    r = np.sort(r)[::-1]  # big leaves first: the back of the stack
    cols = palette[rng.integers(len(palette), size=n)] * rng.uniform(0.75, 1.2, (n, 1))
    cols = np.clip(cols + rng.normal(0, 8, (n, 3)), 0, 255)
    xy, kind = rng.uniform(-0.1, 1.1, (n, 2)) * (w, h), rng.integers(3, size=n)
    aspect, ang = rng.uniform(0.3, 1.0, n), rng.uniform(0, 180, n)
    for i in range(n):
        c, col = (int(xy[i, 0]), int(xy[i, 1])), tuple(float(v) for v in cols[i])
        if kind[i] == 0:
            cv2.circle(img, c, int(r[i]), col, -1, cv2.LINE_AA)
        elif kind[i] == 1:
            cv2.ellipse(img, c, (int(r[i]), int(r[i] * aspect[i])), ang[i], 0, 360, col, -1, cv2.LINE_AA)
        else:
            box = cv2.boxPoints(((xy[i, 0], xy[i, 1]), (2 * r[i], 2 * r[i] * aspect[i]), ang[i]))
            cv2.fillConvexPoly(img, box.astype(np.int32), col, cv2.LINE_AA)
    if rng.random() < 0.5:  # a slight surface texture over the leaves
        tex = _noise(rng, h, w, 1.0, coarsest=8) - 0.5
        img = cv2.convertScaleAbs(img.astype(np.float32) * (1 + rng.uniform(0.05, 0.2) * tex[..., None]))
    return img


def _fractal(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Pink / brown noise (beta 1..3) coloured through a random 2-3 colour palette (plaster, stone, carpet)."""
    field = _noise(rng, h, w, rng.uniform(1.0, 3.0))
    return _palette_map(field, _related(rng, int(rng.integers(2, 4))))


def _pattern(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Wood grain, stripes, checkers, tiles or weave at random period, angle and contrast."""
    yy, xx = np.mgrid[:h, :w].astype(np.float32)
    a = rng.uniform(0, np.pi)
    ca, sa = np.float32(np.cos(a)), np.float32(np.sin(a))
    u, v = xx * ca + yy * sa, yy * ca - xx * sa
    period = np.float32(max(h, w) * rng.uniform(0.02, 0.2))
    kind = int(rng.integers(5))
    if kind == 0:  # wood: stripes warped by low-frequency noise, plus fine grain
        warp = _noise(rng, h, w, 3.0) * np.float32(rng.uniform(0.5, 2.5) * 2 * np.pi)
        rings = (0.5 + 0.5 * np.sin(u * np.float32(2 * np.pi / period) + warp)) ** rng.uniform(1, 4)
        field = 0.15 + 0.7 * rings + 0.15 * _noise(rng, h, w, 1.0, 8)
    elif kind == 1:  # stripes (painted wall, blinds, fabric)
        field = 0.5 + 0.5 * np.sin(u * np.float32(2 * np.pi / period))
        field = np.clip((field - 0.5) * rng.uniform(1, 6) + 0.5, 0, 1)
    elif kind == 2:  # checkers
        field = 0.5 + 0.5 * np.tanh(4 * np.sin(u * (np.pi / period)) * np.sin(v * (np.pi / period)))
    elif kind == 3:  # tiles: grout lines on a grid, per-tile shade
        iu, iv = np.floor(u / period), np.floor(v / period)
        d = np.maximum(np.abs(u / period - iu - 0.5), np.abs(v / period - iv - 0.5))  # 0.5 on the grout
        shades = rng.uniform(0.6, 1.0, (8, 8)).astype(np.float32)
        tile = shades[iu.astype(np.int64) % 8, iv.astype(np.int64) % 8]
        field = np.clip((0.5 - d) / np.float32(rng.uniform(0.02, 0.08)), 0, 1) * tile
    else:  # weave: two fine crossed gratings
        p = np.float32(max(period / 4, 2.5))
        threads = np.sin(u * (2 * np.pi / p)) * np.sin(v * (np.pi / p))
        field = 0.375 + 0.25 * (threads + _noise(rng, h, w, 2.0))
    field = cv2.GaussianBlur(np.clip(field, 0, 1).astype(np.float32), (3, 3), 0.7)  # anti-alias
    return _palette_map(field, _related(rng, 2))


def _shapes(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A smooth colour gradient with a few flat shapes and lines (like :func:`handkit.render.background`)."""
    c = _related(rng, 2)
    ang = rng.uniform(0, 2 * np.pi)
    g = np.linspace(0.0, 1.0, 6)
    t = g[None, :] * np.cos(ang) + g[:, None] * np.sin(ang)
    t = (t - t.min()) / max(t.max() - t.min(), 1e-6)
    low = c[0] + t[..., None] * (c[1] - c[0]) + rng.normal(0, rng.uniform(3, 20), (6, 6, 3))
    img = cv2.resize(np.clip(low, 0, 255).astype(np.uint8), (w, h), interpolation=cv2.INTER_CUBIC)
    side = min(h, w)
    for col in _colours(rng, int(rng.integers(1, 8)), vivid=0.2):
        col = tuple(float(v) for v in col)
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        s = int(rng.integers(side // 16, side // 3) + 1)
        kind = rng.integers(3)
        if kind == 0:
            cv2.circle(img, (x, y), s // 2 + 1, col, -1, cv2.LINE_AA)
        elif kind == 1:
            cv2.rectangle(img, (x, y), (x + s, y + int(rng.integers(side // 16, side // 3) + 1)), col, -1)
        else:
            end = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.line(img, (x, y), end, col, int(rng.integers(1, max(2, side // 20))), cv2.LINE_AA)
    return img


_FAMILIES = {"dead_leaves": _dead_leaves, "fractal": _fractal, "pattern": _pattern, "shapes": _shapes}


def background_texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Random (height, width, 3) uint8 RGB background: one family of :data:`FAMILIES` (or, one time in
    four, two blended with a constant or a soft-noise mask), then a colour cast, a contrast change and
    a soft vignette or lighting gradient."""
    first = FAMILIES[rng.integers(len(FAMILIES))]
    img = _FAMILIES[first](rng, height, width)
    if rng.random() < 0.25:
        img = img.astype(np.float32)
        other = _FAMILIES[FAMILIES[rng.integers(len(FAMILIES))]](rng, height, width).astype(np.float32)
        if rng.random() < 0.5:
            alpha = np.float32(rng.uniform(0.2, 0.5))
        else:  # a soft-edged region of the other surface (poster, cloth, a second wall)
            alpha = np.clip(
                (_noise(rng, height, width, 3.0) - np.float32(rng.uniform(0.3, 0.7))) * 8 + 0.5, 0, 1
            )[..., None]
        img += alpha * (other - img)
    mean = np.array(cv2.mean(img)[:3])
    contrast, cast = rng.uniform(0.6, 1.15), rng.uniform(0.85, 1.15, 3)
    img = cv2.transform(img, np.concatenate([np.eye(3) * contrast, ((cast - contrast) * mean)[:, None]], 1))
    g = np.linspace(-0.5, 0.5, 9)  # the smooth light field on a 9 x 9 grid, upsampled
    if rng.random() < 0.5:  # vignette
        light = 1 - rng.uniform(0.1, 0.6) * 2 * (g[None, :] ** 2 + g[:, None] ** 2)
    else:  # a light from one side
        a = rng.uniform(0, 2 * np.pi)
        light = 1 + rng.uniform(0.1, 0.5) * (g[None, :] * np.cos(a) + g[:, None] * np.sin(a))
    light = cv2.resize(light.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
    return cv2.convertScaleAbs(img * light[..., None])


def _draw_object(dst: np.ndarray, kind: int, poly: np.ndarray, line_px: int, origin: tuple) -> None:
    """Fill one distractor outline (px, relative to ``origin`` in ``dst``) with 255, anti-aliased."""
    pts = np.round((poly + origin) * 16).astype(np.int32)  # 4 fractional bits
    if kind == 3:  # pen: a thick line with round caps
        cv2.line(dst, tuple(pts[0]), tuple(pts[1]), 255, line_px, cv2.LINE_AA, 4)
        return
    cv2.fillPoly(dst, [pts], 255, cv2.LINE_AA, 4)
    if line_px:  # rounded box: the outline drawn thick rounds the corners
        cv2.polylines(dst, [pts], True, 255, line_px, cv2.LINE_AA, 4)


def add_distractors(rng: np.random.Generator, rgb: np.ndarray) -> None:
    """Paint 0-6 clutter objects (blobs, bars, rounded boxes, pens; some skin-toned) onto ``rgb``
    (uint8 (H, W, 3) RGB) in place, each with a shading gradient and a soft drop shadow from one
    light. Call it on the background, before compositing the foreground: objects may cover any pixel."""
    h, w = rgb.shape[:2]
    side = min(h, w)
    sun = rng.uniform(0, 2 * np.pi)
    for _ in range(int(rng.integers(0, 7))):
        size = side * rng.uniform(0.08, 0.4)
        kind = int(rng.integers(4))  # blob, bar, rounded box, pen
        col = _skin_like(rng) if rng.random() < 0.3 else _colours(rng, 1, vivid=0.3)[0]
        off = size * rng.uniform(0.03, 0.12) * np.array([np.cos(sun), np.sin(sun)])
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        ang = rng.uniform(0, np.pi)
        axis = np.array([np.cos(ang), np.sin(ang)])
        thick, line_px = size * rng.uniform(*((0.5, 1.0), (0.1, 0.25), (0.4, 0.9), (0.03, 0.08))[kind]), 0
        if kind == 0:  # blob: a few random harmonics of the radius
            th = np.linspace(0, 2 * np.pi, 24, endpoint=False)
            harm = sum(rng.uniform(0, 0.15) * np.cos(k * th + rng.uniform(0, 2 * np.pi)) for k in (2, 3, 4))
            poly = np.stack([np.cos(th), np.sin(th)], 1) * (0.5 * size * (1 + harm))[:, None]
        elif kind == 3:
            poly, line_px = np.array([-axis, axis]) * 0.5 * size, int(max(2, thick))
        else:
            poly = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * 0.5 * np.array([size, thick])
            poly = poly @ np.array([[axis[0], axis[1]], [-axis[1], axis[0]]])
            if kind == 2:
                poly, line_px = poly * 0.7, int(max(2, 0.3 * thick))
        ksize = int(size * 0.1) * 2 + 3  # shadow blur
        pad = int(np.abs(poly).max() + line_px / 2 + np.abs(off).max() + ksize / 2 + 2)
        x0, y0 = max(int(cx) - pad, 0), max(int(cy) - pad, 0)
        x1, y1 = min(int(cx) + pad, w), min(int(cy) + pad, h)
        if x1 - x0 < 2 or y1 - y0 < 2:
            continue
        roi = rgb[y0:y1, x0:x1].astype(np.float32)
        shadow = np.zeros(roi.shape[:2], np.uint8)
        _draw_object(shadow, kind, poly, line_px, (cx - x0 + off[0], cy - y0 + off[1]))
        shadow = cv2.GaussianBlur(shadow, (ksize, ksize), 0).astype(np.float32)
        roi *= (1 - shadow * np.float32(rng.uniform(0.2, 0.5) / 255))[..., None]
        mask = np.zeros(roi.shape[:2], np.uint8)
        _draw_object(mask, kind, poly, line_px, (cx - x0, cy - y0))
        xs = np.arange(x0, x1, dtype=np.float32) - np.float32(cx)
        ys = np.arange(y0, y1, dtype=np.float32)[:, None] - np.float32(cy)
        if kind == 3:  # cylinder: a highlight off the axis, darker sides
            across = xs * np.float32(-2 * axis[1] / thick) + ys * np.float32(2 * axis[0] / thick)
            across = across.clip(-1, 1)
            shade = 1 + 0.3 * np.exp(-4 * (across - 0.3) ** 2) - 0.35 * across * across
        else:  # a linear gradient across the object
            g, amp = rng.uniform(0, 2 * np.pi), rng.uniform(0.1, 0.35) / size
            shade = 1 + xs * np.float32(amp * np.cos(g)) + ys * np.float32(amp * np.sin(g))
        alpha = mask.astype(np.float32)[..., None] * np.float32(1 / 255)
        roi += alpha * (shade[..., None] * col - roi)
        rgb[y0:y1, x0:x1] = cv2.convertScaleAbs(roi)


def _motion_kernel(length: float, angle: float) -> np.ndarray:
    """Odd-sized float32 line kernel of ``length`` px at ``angle``, symmetric about its centre, sum 1."""
    half = int(np.ceil(length / 2)) + 1
    kern = np.zeros((2 * half + 1, 2 * half + 1), np.float32)
    for t in np.linspace(-length / 2, length / 2, 4 * half + 1):
        x, y = half + t * np.cos(angle), half + t * np.sin(angle)
        ix, iy = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - ix, y - iy  # bilinear splat: the point set is symmetric, so the kernel is too
        kern[iy : iy + 2, ix : ix + 2] += np.array(
            [[(1 - fx) * (1 - fy), fx * (1 - fy)], [(1 - fx) * fy, fx * fy]], np.float32
        )
    return kern / kern.sum()


def camera_effects(rng: np.random.Generator, rgb: np.ndarray) -> np.ndarray:
    """A random camera pipeline on the composited frame, uint8 (H, W, 3) RGB -> a new uint8 (H, W, 3):
    white balance (per-channel gain 0.85-1.15), exposure (x0.76-1.32), gamma 0.85-1.2 and an S / flat
    tone curve; defocus (p 0.25, Gaussian sigma 0.4-1.3 px at 256 px) or motion blur (p 0.15, 1.5-5 px
    at 256 px); shot + read noise (p 0.9, sometimes low-frequency chroma noise); sharpening (p 0.15);
    JPEG at quality 30-95 (p 0.6). Pixels never move: blur kernels are centred and symmetric."""
    h, w = rgb.shape[:2]
    scale = min(h, w) / 256.0
    x = np.linspace(0.0, 1.0, 256)[:, None]
    gain = rng.uniform(0.85, 1.15, 3) * 2 ** rng.uniform(-0.4, 0.4)  # white balance x exposure
    y = np.clip(x * gain, 0, 1) ** (1 / rng.uniform(0.85, 1.2))
    y = y + rng.uniform(-0.3, 0.5) * (y * y * (3 - 2 * y) - y)  # > 0: more contrast, < 0: flatter
    out = cv2.LUT(rgb, np.round(np.clip(y, 0, 1) * 255).astype(np.uint8).reshape(1, 256, 3))
    blur = rng.random()
    if blur < 0.25:
        out = cv2.GaussianBlur(out, (0, 0), max(rng.uniform(0.4, 1.3) * scale, 0.3))
    elif blur < 0.4:
        kernel = _motion_kernel(max(rng.uniform(1.5, 5.0) * scale, 1.0), rng.uniform(0, np.pi))
        out = cv2.filter2D(out, -1, kernel)
    if rng.random() < 0.9:
        f = out.astype(np.float32)
        shot, read = rng.uniform(0.01, 0.2), rng.uniform(0.5, 3.0)
        luma = cv2.cvtColor(out, cv2.COLOR_RGB2GRAY).astype(np.float32)
        sigma = cv2.sqrt(luma * np.float32(shot) + np.float32(read * read))
        noise = rng.standard_normal(f.shape, dtype=np.float32)
        noise *= sigma[..., None]
        f += noise
        if rng.random() < 0.3:
            chroma = rng.standard_normal((max(h // 4, 1), max(w // 4, 1), 3), dtype=np.float32)
            chroma *= np.float32(rng.uniform(1.0, 4.0))
            f += cv2.resize(chroma, (w, h), interpolation=cv2.INTER_LINEAR)
        out = cv2.convertScaleAbs(np.maximum(f, 0, out=f))
    if rng.random() < 0.15:
        soft = cv2.GaussianBlur(out, (0, 0), 1.0)
        amount = rng.uniform(0.2, 0.7)  # unsharp mask
        out = cv2.addWeighted(out, 1 + amount, soft, -amount, 0)
    if rng.random() < 0.6:
        quality = [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(30, 96))]
        _, buf = cv2.imencode(".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR), quality)
        out = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return out
