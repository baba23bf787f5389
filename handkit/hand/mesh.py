"""A closed, smooth hand surface skinned to the kinematic hand: template built once, posed by linear blend skinning.

The template is the zero-level set of a signed distance field in the rest pose of
:mod:`handkit.hand.kinematics` (right hand, mm, scale 1, fingers slightly spread so they do not
fuse): tapered finger capsules, a rounded palm slab with thenar and hypothenar pads, dorsal
knuckles, a thumb web and an oval wrist / forearm, joined by a polynomial smooth minimum. Surface
nets (one vertex per grid cell crossing the surface, one quad per crossing grid edge) extract it
as a watertight triangle mesh, and each vertex is pulled onto the surface along the field's
gradient.

Skinning: 16 bones, the root (palm, wrist, forearm: the hand frame) and the 3 bones of each finger.
A vertex's weights fall off with its distance to each bone's own primitives beyond the nearest one
(to zero within :data:`SKIN_BLEND_MM`),
restricted to the nearest bone and its kinematic neighbours, so a finger never drags its
neighbour. :func:`pose_mesh` maps the template through the bone transforms of any
:func:`~handkit.hand.kinematics.forward_kinematics` pose (a left hand is the mirrored right one).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools

import numpy as np

from handkit.hand.kinematics import FINGER_CHAINS, MIRROR, forward_kinematics
from handkit.hand.shape import JOINT_RADII, PALM_OUTLINE

#: Rest pose of the template: joint angles (5, 4) deg, fingers spread (MCP abduction) so that
#: adjacent fingers stay apart in the field, thumb slightly opened.
TEMPLATE_ANGLES = np.array(
    [[0.0, 10.0, 0.0, 0.0], [0.0, 9.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, -9.0, 0.0, 0.0],
     [0.0, -17.0, 0.0, 0.0]]
)
#: Grid step of the surface extraction, mm (about 13 k vertices).
VOXEL_MM = 2.4
#: The palm's in-plane margin beyond the finger base joints and its half thickness, mm.
PALM_MARGIN_MM, PALM_HALF_THICKNESS_MM = 8.0, 13.0
#: Finger cross-section: width / thickness (palm to back).
FINGER_FLATTEN = 1.15
#: Smooth-minimum width between the parts, mm.
BLEND_MM = 5.0
#: Forearm length kept below the wrist, mm; vertices below ``FOREARM_START_MM`` (hand frame y) are forearm.
FOREARM_MM, FOREARM_START_MM = 110.0, -12.0
#: Skinning blend width: a bone whose primitives lie d mm further than the nearest bone's weighs
#: (1 - d / SKIN_BLEND_MM)^2 (before normalising), so a vertex beyond it follows one bone rigidly.
SKIN_BLEND_MM = 7.0

#: Vertex regions (rest pose): skin, nail, forearm (below the wrist crease).
REGION_SKIN, REGION_NAIL, REGION_FOREARM = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class HandTemplate:
    """The rest-pose surface (right hand, mm, hand frame) and its skinning.

    vertices (V, 3) float64 and their unit normals (V, 3); faces (F, 3) int32, counter-clockwise seen from outside; weights (V, 16)
    float64 rows summing to 1 (bone 0 root, bone 1 + 3 f + k: bone k of finger f); rest_inverse
    (16, 4, 4) the inverse rest transform of each bone; region (V,) uint8 (:data:`REGION_SKIN`, ...);
    palmar (V,) float64 in [-1, 1], the normal's palmar component (+1 palm, -1 back);
    crease (V,) float64 in [0, 1], closeness to a finger joint (for the skin's creases).
    """

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    rest_inverse: np.ndarray
    region: np.ndarray
    palmar: np.ndarray
    crease: np.ndarray


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points p (N, 3) to the segment a-b and the closest parameter t in [0, 1]."""
    d = b - a
    t = np.clip((p - a) @ d / max(d @ d, 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * d), axis=1), t


def _capsule(p: np.ndarray, a, b, ra: float, rb: float, flat_axis=None, flat: float = 1.0) -> np.ndarray:
    """Signed distance (N,) to a capsule tapering from radius ra at a to rb at b; ``flat`` > 1
    thins it by that factor along the unit ``flat_axis`` (an oval cross-section, approximately)."""
    a = np.asarray(a, float)
    if flat_axis is not None:
        p = p + (flat - 1.0) * ((p - a) @ flat_axis)[:, None] * flat_axis
    dist, t = _segment_distance(p, a, np.asarray(b, float))
    return dist - (ra + t * (rb - ra))


def _smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two fields, blending within k mm."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k / 4.0


def _palm(p: np.ndarray) -> np.ndarray:
    """Signed distance to the palm: the convex outline of handkit.hand.shape (through the finger
    base joints) grown by PALM_MARGIN_MM in its plane, +- PALM_HALF_THICKNESS_MM thick (a little
    thinner distally), edges rounded."""
    radius = 7.0
    outline = PALM_OUTLINE[:, :2]
    centre = outline.mean(0)
    edges = np.roll(outline, -1, 0) - outline
    normals = np.stack([edges[:, 1], -edges[:, 0]], 1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    if ((centre - outline) * normals).sum(1).mean() > 0:  # outward normals
        normals = -normals
    d2 = ((p[:, None, :2] - outline[None]) * normals[None]).sum(-1).max(1) + radius - PALM_MARGIN_MM
    half = PALM_HALF_THICKNESS_MM * (1.0 - 0.25 * np.clip((p[:, 1] - 20.0) / 70.0, 0.0, 1.0)) - radius
    w = np.stack([d2, np.abs(p[:, 2]) - half], 1)
    return np.minimum(w.max(1), 0.0) + np.linalg.norm(np.maximum(w, 0.0), axis=1) - radius


def _bone_fields(p: np.ndarray, joints: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(16, N) signed distance of each bone's own primitives (bone 0: palm, pads, knuckles, web,
    wrist, forearm; the others: the finger phalanges, the distal one ending round at the tip)."""
    fields = np.empty((16, len(p)))
    root = _palm(p)
    pads = [
        ((13.0, 12.0, 6.0), (22.0, 40.0, 5.0), 11.0, 9.0),     # thenar eminence
        ((-18.0, 14.0, 5.0), (-25.0, 58.0, 4.0), 9.0, 7.5),    # hypothenar
        ((-9.0, 4.0, 0.0), (-9.0, -FOREARM_MM, 0.0), 17.0, 21.0),  # wrist / forearm, oval: two capsules
        ((9.0, 4.0, 0.0), (9.0, -FOREARM_MM, 0.0), 17.0, 21.0),
    ]
    for a, b, ra, rb in pads:
        root = _smooth_min(root, _capsule(p, a, b, ra, rb), BLEND_MM)
    for f in range(1, 5):  # dorsal knuckles over the MCP heads
        knuckle = joints[FINGER_CHAINS[f, 0]] + [0.0, -3.0, -4.0]
        root = _smooth_min(root, _capsule(p, knuckle, knuckle, 8.5, 8.5), 3.0)
    root = _smooth_min(root, _capsule(p, (18.0, 50.0, 2.0), joints[2] - frames[0, 1][:, 1] * 6.0, 8.0, 8.5),
                       BLEND_MM)  # thumb web
    fields[0] = root
    for f in range(5):
        ch = FINGER_CHAINS[f]
        for k in range(3):
            a, b = joints[ch[k]], joints[ch[k + 1]]
            if k == 2:  # the round end touches the tip joint
                b = b - frames[f, 2][:, 1] * JOINT_RADII[f, 3]
            ra = JOINT_RADII[f, k] * (1.12 if (f == 0 and k == 0) else 1.0)
            widen = FINGER_FLATTEN ** 0.5  # as wide, a little flatter palm to back
            fields[1 + 3 * f + k] = _capsule(p, a, b, ra * widen, JOINT_RADII[f, k + 1] * widen,
                                             frames[f, k][:, 2], FINGER_FLATTEN)
    return fields


def _hand_field(p: np.ndarray, joints: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hand's signed distance (N,) (smooth union of the bone fields) and the bone fields (16, N)."""
    fields = _bone_fields(p, joints, frames)
    sdf = fields[0]
    for f in range(5):
        finger = fields[1 + 3 * f]
        for k in (1, 2):
            finger = _smooth_min(finger, fields[1 + 3 * f + k], 2.0)
        sdf = _smooth_min(sdf, finger, BLEND_MM)
    return sdf, fields


def _surface_nets(sdf: np.ndarray, origin: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Naive surface nets on a grid field (X, Y, Z) -> vertices (V, 3) mm, faces (F, 3) int32.

    One vertex per cell whose 8 corners change sign (the mean of its edges' zero crossings); one
    quad per grid edge that crosses the surface, joining the 4 cells around it, split into two
    triangles wound counter-clockwise seen from outside (the field is negative inside).
    """
    inside = sdf < 0
    nx, ny, nz = sdf.shape
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    cell_in = np.stack([inside[i:nx - 1 + i, j:ny - 1 + j, k:nz - 1 + k] for i, j, k in corners])
    active = cell_in.any(0) & ~cell_in.all(0)
    cell_index = np.full(active.shape, -1, np.int64)
    cells = np.argwhere(active)
    cell_index[tuple(cells.T)] = np.arange(len(cells))
    # vertex: mean of the zero crossings on the cell's 12 edges
    acc = np.zeros((len(cells), 3))
    cnt = np.zeros(len(cells))
    for a in range(8):
        for b in range(a + 1, 8):
            if np.abs(corners[a] - corners[b]).sum() != 1:
                continue
            va = sdf[tuple((cells + corners[a]).T)]
            vb = sdf[tuple((cells + corners[b]).T)]
            cross = (va < 0) != (vb < 0)
            t = np.where(cross, va / np.where(cross, va - vb, 1.0), 0.0)
            pos = corners[a] + t[:, None] * (corners[b] - corners[a])
            acc[cross] += pos[cross]
            cnt[cross] += 1
    vertices = origin + (cells + acc / cnt[:, None]) * step
    quads = []
    for axis in range(3):
        # grid edges from point g to g + e_axis that cross the surface; the 4 cells sharing the edge
        # are g - u - v, g - u, g, g - v for the two other axes u, v
        u, v = [ax for ax in range(3) if ax != axis]
        sl0 = [slice(1, n - 1) for n in sdf.shape]
        sl0[axis] = slice(0, sdf.shape[axis] - 1)
        sl1 = list(sl0)
        sl1[axis] = slice(1, sdf.shape[axis])
        a_in, b_in = inside[tuple(sl0)], inside[tuple(sl1)]
        cross = a_in != b_in
        g = np.argwhere(cross)
        g[:, u] += 1
        g[:, v] += 1
        eu, ev = np.eye(3, dtype=np.int64)[u], np.eye(3, dtype=np.int64)[v]
        quad = np.stack([cell_index[tuple((g - eu - ev).T)], cell_index[tuple((g - ev).T)],
                         cell_index[tuple(g.T)], cell_index[tuple((g - eu).T)]], 1)
        flip = ~a_in[tuple(np.argwhere(cross).T)]  # outside -> inside along +axis: reverse
        if axis == 1:  # (u, v) = (x, z) is a left-handed pair with y: reverse the other way
            flip = ~flip
        quad[flip] = quad[flip][:, ::-1]
        quads.append(quad)
    quads = np.concatenate(quads)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int32)
    return vertices, faces


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals of a mesh (faces counter-clockwise from outside)."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = np.zeros_like(vertices)
    idx = faces.reshape(-1)
    w = np.repeat(fn, 3, axis=0)
    for ch in range(3):
        n[:, ch] = np.bincount(idx, w[:, ch], minlength=len(vertices))
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _bone_transforms(joints: np.ndarray, frames: np.ndarray, scale: float) -> np.ndarray:
    """(16, 4, 4) bone -> hand-frame transforms: root (scale, no rotation) and each finger bone
    (rotation = its frame, translation = its proximal joint)."""
    T = np.tile(np.eye(4), (16, 1, 1))
    T[0, :3, :3] *= scale
    for f in range(5):
        for k in range(3):
            b = 1 + 3 * f + k
            T[b, :3, :3] = frames[f, k] * scale
            T[b, :3, 3] = joints[FINGER_CHAINS[f, k]]
    return T


@functools.cache
def hand_template() -> HandTemplate:
    """Build the template once per process (about a second): field, surface nets, skinning, regions."""
    joints, frames = forward_kinematics(TEMPLATE_ANGLES)
    lo = np.minimum(joints.min(0), [0.0, -FOREARM_MM, 0.0]) - 28.0
    hi = joints.max(0) + 28.0
    axes = [np.arange(lo[d], hi[d] + VOXEL_MM, VOXEL_MM) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    sdf, _ = _hand_field(grid, joints, frames)
    vertices, faces = _surface_nets(sdf.reshape([len(a) for a in axes]), lo, VOXEL_MM)
    for _ in range(3):  # pull the vertices onto the zero level along the gradient
        e = 0.05
        d0, _ = _hand_field(vertices, joints, frames)
        grad = np.stack([(_hand_field(vertices + e * np.eye(3)[d], joints, frames)[0] - d0) / e
                         for d in range(3)], 1)
        vertices = vertices - (d0 / np.maximum((grad * grad).sum(1), 1e-6))[:, None] * grad
    _, fields = _hand_field(vertices, joints, frames)
    weights = np.ascontiguousarray(_skin_weights(fields))
    rest = _bone_transforms(joints, frames, 1.0)
    normals = vertex_normals(vertices, faces)
    region = np.full(len(vertices), REGION_SKIN, np.uint8)
    region[vertices[:, 1] < FOREARM_START_MM] = REGION_FOREARM
    crease = np.zeros(len(vertices))
    for f in range(5):
        distal = 1 + 3 * f + 2
        tipward = (vertices - joints[FINGER_CHAINS[f, 2]]) @ frames[f, 2][:, 1]
        dorsal = -(normals @ frames[f, 2][:, 2])
        nail = (weights[:, distal] > 0.9) & (dorsal > 0.45) & (tipward > 0.35 * np.linalg.norm(
            joints[FINGER_CHAINS[f, 3]] - joints[FINGER_CHAINS[f, 2]]))
        region[nail] = REGION_NAIL
        for k in (1, 2):  # PIP / DIP (thumb: MCP / IP)
            d = np.linalg.norm(vertices - joints[FINGER_CHAINS[f, k]], axis=1)
            crease = np.maximum(crease, np.exp(-(d / (JOINT_RADII[f, k] * 1.25)) ** 8))
    return HandTemplate(
        vertices=vertices,
        normals=normals,
        faces=np.ascontiguousarray(faces),
        weights=weights,
        rest_inverse=np.linalg.inv(rest),
        region=region,
        palmar=normals[:, 2].copy(),
        crease=crease,
    )


def _bone_neighbours() -> np.ndarray:
    """(16, 16) bool: the kinematic neighbours of each bone (itself, parent, children)."""
    adj = np.eye(16, dtype=bool)
    for f in range(5):
        chain = [0] + [1 + 3 * f + k for k in range(3)]
        for p, c in itertools.pairwise(chain):
            adj[p, c] = adj[c, p] = True
    return adj


def _skin_weights(fields: np.ndarray) -> np.ndarray:
    """(V, 16) weights from the bone fields (16, V): a compact fall-off beyond the nearest bone,
    limited to its kinematic neighbours, normalised."""
    nearest = fields.argmin(0)
    allowed = _bone_neighbours()[nearest]  # (V, 16)
    excess = (fields.T - fields.min(0)[:, None]) / SKIN_BLEND_MM
    w = np.square(np.maximum(1.0 - excess, 0.0)) * allowed
    return w / w.sum(1, keepdims=True)


def pose_mesh(
    template: HandTemplate, angles: np.ndarray, scale: float, side: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Skin the template to joint angles (5, 4) deg at ``scale`` -> vertices (V, 3) mm in the hand
    frame of ``side``, their unit normals (V, 3) (the rest normals turned by the blended rotation),
    and faces (F, 3) counter-clockwise from outside for that side.

    The joints of the same pose are ``forward_kinematics(angles, scale, side)[0]``: the mesh
    follows them exactly at each bone (linear blend skinning; a left hand mirrored x -> -x).
    """
    joints, frames = forward_kinematics(angles, scale, "right")
    M = np.einsum("bij,bjk->bik", _bone_transforms(joints, frames, scale), template.rest_inverse)
    blended = (template.weights @ M[:, :3].reshape(16, 12)).reshape(-1, 3, 4)
    x = template.vertices
    v = (blended[:, :, 0] * x[:, :1] + blended[:, :, 1] * x[:, 1:2] + blended[:, :, 2] * x[:, 2:]
         + blended[:, :, 3])
    n0 = template.normals
    n = blended[:, :, 0] * n0[:, :1] + blended[:, :, 1] * n0[:, 1:2] + blended[:, :, 2] * n0[:, 2:]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    if side == "left":  # a reflection keeps outward normals outward; the winding reverses
        return v @ MIRROR, n @ MIRROR, np.ascontiguousarray(template.faces[:, ::-1])
    if side != "right":
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return v, n, template.faces
