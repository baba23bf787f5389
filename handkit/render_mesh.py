"""Triangle-mesh z-buffer renderer: depth, triangle ids and barycentrics, a shadow map, skin shading.

Geometry is in the camera frame (mm; x right, y down, z forward), pinhole K (3, 3), pixel centres at
integer coordinates (as :func:`handkit.render.project`). :func:`rasterize` covers a pixel with a
triangle when the pixel centre lies inside or on the triangle's projection and the triangle is
nearer there; the depth written is the exact depth of the triangle's plane along that pixel's ray
(1 / z interpolated linearly on the screen), and the barycentrics are perspective-correct, so any
vertex attribute interpolates exactly. No back-face culling: a closed mesh needs none.

:func:`shadow_map` renders the same mesh orthographically along a light, and :func:`shade_skin`
lights the covered pixels: wrapped Lambert (light leaking past the terminator, tinted red as in
skin's subsurface scattering), a hemisphere ambient term, Blinn-Phong specular with a Schlick
Fresnel, and percentage-closer filtered shadows from the first light.
"""

from __future__ import annotations

import functools

import numpy as np

from handkit.render import project


@functools.cache
def _compiled_rasterizer():
    """:func:`_rasterize_triangles` compiled by numba on first use (cached beside the module)."""
    import numba

    return numba.njit(cache=True, nogil=True)(_rasterize_triangles)


def _rasterize_triangles(u, v, z, faces, ortho, zbuf, tri, bary) -> None:
    """z-buffer triangles in place: u, v (V,) float64 px; z (V,) float64 depth (mm, > 1 for a
    perspective view); faces (F, 3); zbuf (H, W) float32 (inf = empty), tri (H, W) int32 (-1 empty),
    bary (H, W, 2) float32 the (perspective-correct) weights of a face's first two vertices.

    ``ortho``: depth and weights interpolate linearly on the screen (a parallel projection); else
    1 / z does (a pinhole projection) and faces with a vertex at z <= 1 mm are skipped.
    """
    height, width = zbuf.shape
    for f in range(faces.shape[0]):
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        z0, z1, z2 = z[i0], z[i1], z[i2]
        if not ortho and (z0 <= 1.0 or z1 <= 1.0 or z2 <= 1.0):
            continue
        x0, y0, x1, y1, x2, y2 = u[i0], v[i0], u[i1], v[i1], u[i2], v[i2]
        area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        if abs(area) < 1e-12:
            continue
        lo_x = max(int(np.ceil(min(x0, x1, x2))), 0)
        hi_x = min(int(np.floor(max(x0, x1, x2))), width - 1)
        lo_y = max(int(np.ceil(min(y0, y1, y2))), 0)
        hi_y = min(int(np.floor(max(y0, y1, y2))), height - 1)
        inv_area = 1.0 / area
        for py in range(lo_y, hi_y + 1):
            for px in range(lo_x, hi_x + 1):
                w0 = ((x1 - px) * (y2 - py) - (y1 - py) * (x2 - px)) * inv_area
                w1 = ((x2 - px) * (y0 - py) - (y2 - py) * (x0 - px)) * inv_area
                w2 = 1.0 - w0 - w1
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                if ortho:
                    depth = w0 * z0 + w1 * z1 + w2 * z2
                    b0, b1 = w0, w1
                else:
                    inv_z = w0 / z0 + w1 / z1 + w2 / z2
                    depth = 1.0 / inv_z
                    b0, b1 = w0 / z0 * depth, w1 / z1 * depth
                if depth < zbuf[py, px]:
                    zbuf[py, px] = depth
                    tri[py, px] = f
                    bary[py, px, 0] = b0
                    bary[py, px, 1] = b1


def rasterize(
    vertices: np.ndarray, faces: np.ndarray, K: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render a mesh (vertices (V, 3) camera-frame mm, faces (F, 3)) through K -> z-buffer (H, W)
    float32 mm (inf = empty), triangle index (H, W) int32 (-1 = empty), barycentrics (H, W, 3)
    float32 (perspective-correct, summing to 1 on covered pixels)."""
    uv = project(vertices, K)
    zbuf = np.full((height, width), np.inf, np.float32)
    tri = np.full((height, width), -1, np.int32)
    bary = np.zeros((height, width, 2), np.float32)
    u, v, z = (np.ascontiguousarray(c, np.float64) for c in (uv[:, 0], uv[:, 1], vertices[:, 2]))
    _compiled_rasterizer()(u, v, z, faces, False, zbuf, tri, bary)
    return zbuf, tri, _full_bary(bary)


def _full_bary(bary2: np.ndarray) -> np.ndarray:
    return np.concatenate([bary2, 1.0 - bary2.sum(-1, keepdims=True)], -1)


def _light_basis(light: np.ndarray) -> np.ndarray:
    """(3, 3) rows: two screen axes perpendicular to the light and the direction away from it."""
    away = -light / np.linalg.norm(light)
    ref = np.array([0.0, 1.0, 0.0]) if abs(away[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = np.cross(ref, away)
    a /= np.linalg.norm(a)
    return np.stack([a, np.cross(away, a), away])


def shadow_map(vertices: np.ndarray, faces: np.ndarray, light: np.ndarray, size: int = 96) -> tuple:
    """Orthographic depth map of the mesh seen from a directional light (``light``: unit vector from
    the surface towards the light) -> (depth map (size, size) float32 mm along the light, the light
    basis (3, 3), the map's origin (2,) mm and its texel size, mm)."""
    basis = _light_basis(light)
    p = vertices @ basis.T
    lo, hi = p[:, :2].min(0), p[:, :2].max(0)
    texel = float((hi - lo).max()) / (size - 3) + 1e-9
    origin = lo - texel
    uv = (p[:, :2] - origin) / texel
    zbuf = np.full((size, size), np.inf, np.float32)
    tri = np.full((size, size), -1, np.int32)
    bary = np.zeros((size, size, 2), np.float32)
    u, v, z = (np.ascontiguousarray(c, np.float64) for c in (uv[:, 0], uv[:, 1], p[:, 2]))
    _compiled_rasterizer()(u, v, z, faces, True, zbuf, tri, bary)
    return zbuf, basis, origin, texel


def shadow_factor(points: np.ndarray, normals: np.ndarray, smap: tuple) -> np.ndarray:
    """(N,) in [0, 1], the lit fraction of points (N, 3) with normals (N, 3) in a shadow map
    (:func:`shadow_map`), 3 x 3 percentage-closer filtered with a slope-scaled depth bias."""
    zmap, basis, origin, texel = smap
    p = points @ basis.T
    uv = (p[:, :2] - origin) / texel
    cos = np.clip(-(normals @ basis[2]), 0.05, 1.0)  # normal . towards light
    bias = 1.0 + 1.5 * texel * np.sqrt(1.0 - cos * cos) / cos
    size = zmap.shape[0]
    lit = np.zeros(len(points))
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            x = np.clip(np.rint(uv[:, 0]).astype(int) + dx, 0, size - 1)
            y = np.clip(np.rint(uv[:, 1]).astype(int) + dy, 0, size - 1)
            lit += p[:, 2] <= zmap[y, x] + bias
    return lit / 9.0


def shade_skin(
    albedo: np.ndarray,
    normals: np.ndarray,
    points: np.ndarray,
    lights: np.ndarray,
    light_colors: np.ndarray,
    ambient: tuple[np.ndarray, np.ndarray],
    shininess: float,
    specular: float,
    wrap: float,
    lit: np.ndarray | None = None,
) -> np.ndarray:
    """Skin radiance (N, 3) float32, linear 0..~1.5, of N surface points.

    albedo (N, 3) 0..1; normals (N, 3) unit, outward; points (N, 3) camera-frame mm; lights (L, 3)
    unit vectors towards each light, light_colors (L, 3) their radiance; ambient (sky (3,),
    ground (3,)) radiance from above / below the image (-y / +y); wrap in [0, 1): how far light
    leaks past the terminator (the leaked part is tinted red, as skin scatters red light furthest);
    lit (N,) the first light's shadow factor (None: unshadowed).
    """
    view = -points / np.linalg.norm(points, axis=1, keepdims=True)
    up = np.clip(-normals[:, 1], -1.0, 1.0)[:, None]  # towards -y: the sky
    sky, ground = ambient
    out = albedo * (0.5 * (1 + up) * sky + 0.5 * (1 - up) * ground)
    scatter_tint = np.array([1.0, 0.35, 0.22])
    for k in range(len(lights)):
        ndl = normals @ lights[k]
        lambert = np.maximum(ndl, 0.0)
        wrapped = np.maximum((ndl + wrap) / (1.0 + wrap), 0.0)
        shadow = lit[:, None] if (k == 0 and lit is not None) else 1.0
        half = lights[k] + view
        half /= np.maximum(np.linalg.norm(half, axis=1, keepdims=True), 1e-9)
        ndh = np.maximum((normals * half).sum(1), 0.0)
        fresnel = 0.04 + 0.96 * (1.0 - np.maximum((view * normals).sum(1), 0.0)) ** 5
        spec = specular * (ndh**shininess) * (shininess + 2) / 8.0 * (0.4 + fresnel) * (lambert > 0)
        diffuse = albedo * lambert[:, None] + albedo * scatter_tint * (wrapped - lambert)[:, None]
        out = out + shadow * light_colors[k] * (diffuse + spec[:, None])
    return out.astype(np.float32)
