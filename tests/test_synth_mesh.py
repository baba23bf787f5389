"""The realistic synthetic renderer: the skinned hand surface, the triangle z-buffer, and exact labels."""

from __future__ import annotations

import filecmp

import numpy as np
import pytest

from handkit import render_mesh
from handkit.data.synth import generate_dataset, render_sample
from handkit.data.synth.render import LABEL_BODY, compose_mesh, mesh_hand
from handkit.hand.gestures import GESTURES
from handkit.hand.kinematics import FINGER_CHAINS, forward_kinematics
from handkit.hand.mesh import TEMPLATE_ANGLES, hand_template, pose_mesh
from handkit.render import project
from handkit.skeleton import FINGER_TIPS

LABEL = {"left": 2, "right": 3}


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    t = v[f]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def test_template_is_a_closed_outward_surface():
    tpl = hand_template()
    f = tpl.faces
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts % 2 == 0).all()  # no boundary: every edge has a face on each side
    assert (counts == 2).mean() > 0.999
    vol = _signed_volume(tpl.vertices, f)
    assert 300e3 < vol < 700e3  # mm^3: positive (outward winding), a hand plus 12 cm of forearm
    np.testing.assert_allclose(tpl.weights.sum(1), 1.0, atol=1e-12)
    assert (np.linalg.norm(tpl.normals, axis=1) > 0.999).all()


def test_pose_at_rest_is_the_template_and_bones_move_rigidly():
    tpl = hand_template()
    v, n, f = pose_mesh(tpl, TEMPLATE_ANGLES, 1.0, "right")
    np.testing.assert_allclose(v, tpl.vertices, atol=1e-9)
    np.testing.assert_allclose(n, tpl.normals, atol=1e-9)
    angles = GESTURES["A"]
    joints, _ = forward_kinematics(angles, 1.1, "right")
    rest_joints, _ = forward_kinematics(TEMPLATE_ANGLES)
    v, n, f = pose_mesh(tpl, angles, 1.1, "right")
    for finger in range(5):  # vertices owned by a distal phalanx keep their (scaled) offset from its joints
        bone = 1 + 3 * finger + 2
        own = tpl.weights[:, bone] == 1.0
        assert own.sum() > 20
        dip, tip = FINGER_CHAINS[finger, 2], FINGER_CHAINS[finger, 3]
        for j in (dip, tip):
            d_rest = np.linalg.norm(tpl.vertices[own] - rest_joints[j], axis=1)
            np.testing.assert_allclose(np.linalg.norm(v[own] - joints[j], axis=1), 1.1 * d_rest, atol=1e-6)
    assert _signed_volume(v, f) > 0
    vl, nl, fl = pose_mesh(tpl, angles, 1.1, "left")  # the mirror image, still wound outward
    np.testing.assert_allclose(vl, v * [-1.0, 1.0, 1.0])
    assert _signed_volume(vl, fl) > 0
    np.testing.assert_allclose(nl, n * [-1.0, 1.0, 1.0])


def _ray_hits(origins_uv: np.ndarray, K: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Nearest hit depth (N,) of each pixel's ray with the mesh, brute force (inf: no hit)."""
    rays = np.stack([(origins_uv[:, 0] - K[0, 2]) / K[0, 0], (origins_uv[:, 1] - K[1, 2]) / K[1, 1],
                     np.ones(len(origins_uv))], 1)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    e1, e2 = b - a, c - a
    p = np.cross(rays[:, None, :], e2[None])
    det = (p * e1[None]).sum(-1)
    inv = 1.0 / np.where(np.abs(det) > 1e-12, det, np.nan)
    s = -a[None]
    bu = (s * p).sum(-1) * inv
    q = np.cross(s, e1[None])
    bv = (q * rays[:, None, :]).sum(-1) * inv
    t = (q * e2[None]).sum(-1) * inv
    ok = (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (t > 0)
    return np.where(ok, t, np.inf).min(1)  # t is the depth: the ray's z component is 1


def test_rasterizer_depth_is_the_nearest_surface_along_each_ray():
    tpl = hand_template()
    v, _, f = pose_mesh(tpl, GESTURES["F"], 1.0, "right")
    R = np.diag([1.0, -1.0, -1.0])  # palm towards the camera, fingers up
    v = v @ R.T + [0.0, 20.0, 420.0]
    K = np.array([[90.0, 0.0, 31.5], [0.0, 90.0, 31.5], [0.0, 0.0, 1.0]])
    zbuf, tri, bary = render_mesh.rasterize(v, f, K, 64, 64)
    assert 500 < (tri >= 0).sum() < 64 * 64
    rng = np.random.default_rng(0)
    px = rng.integers(0, 64, (300, 2))
    hit = _ray_hits(px.astype(float), K, v, f)
    z = zbuf[px[:, 1], px[:, 0]]
    both = np.isfinite(hit) & np.isfinite(z)
    assert (np.isfinite(hit) == np.isfinite(z)).mean() > 0.98  # disagreements only on silhouette edges
    np.testing.assert_allclose(z[both], hit[both], atol=0.05)
    on = tri >= 0  # the barycentrics rebuild the pixel: the interpolated point projects onto it
    ys, xs = np.nonzero(on)
    pts = (v[f[tri[ys, xs]]] * bary[ys, xs][:, :, None]).sum(1)
    np.testing.assert_allclose(project(pts, K), np.stack([xs, ys], 1), atol=2e-3)
    np.testing.assert_allclose(pts[:, 2], zbuf[ys, xs], rtol=1e-5)


@pytest.fixture(scope="module")
def mesh_frames():
    frames = [render_sample(4, i, "crops", 96, renderer="mesh")[1] for i in range(8)]
    frames += [render_sample(4, i, "scenes", 128, renderer="mesh")[1] for i in range(3)]
    return frames


def test_labels_are_exact_and_the_surface_encloses_the_joints(mesh_frames):
    for frame in mesh_frames:
        h, w = frame.mask.shape
        assert frame.rgb.shape == (h, w, 3) and frame.rgb.dtype == np.uint8
        for hand in frame.hands:
            np.testing.assert_allclose(hand.kp2d, project(hand.kp3d, frame.K), atol=1e-9)
            ij = np.rint(hand.kp2d).astype(int)
            inside = (ij >= 0).all(1) & (ij[:, 0] < w) & (ij[:, 1] < h)
            inner = inside & ~np.isin(np.arange(21), FINGER_TIPS)  # a fingertip lies on the surface
            x, y = ij[inner, 0], ij[inner, 1]
            # every other joint is inside the closed surface: its pixel shows a surface before it
            assert (frame.mask[y, x] > 0).all()
            assert (frame.depth[y, x].astype(float) <= hand.kp3d[inner, 2] + 0.5).all()
            vis = hand.kp2d_state == 2
            assert vis.sum() >= 4
            vx, vy = ij[vis, 0], ij[vis, 1]
            assert (frame.mask[vy, vx] == LABEL[hand.side]).all()  # visible joints: their own hand
            box = hand.box
            assert (hand.kp2d[vis] >= box[:2] - 1).all() and (hand.kp2d[vis] <= box[2:] + 1).all()
        assert (frame.depth > 0).all()


def test_depth_at_the_mask_is_the_rendered_surface():
    rng = np.random.default_rng(3)
    R = np.diag([1.0, -1.0, -1.0])
    hand = mesh_hand(rng, GESTURES["5"], 1.0, "left", R, np.array([0.0, 40.0, 380.0]),
                     np.array([0.8, 0.6, 0.5]), np.array([0.2, 0.2, 0.6]))
    K = np.array([[100.0, 0.0, 47.5], [0.0, 100.0, 47.5], [0.0, 0.0, 1.0]])
    _, depth, mask, _ = compose_mesh(rng, [hand], None, K, 96, 96)
    z_ref, tri, _ = render_mesh.rasterize(hand.vertices, hand.faces, K, 96, 96)
    fg = mask > 0
    assert fg.sum() > 1000 and (mask == LABEL["left"]).sum() > 500 and (mask == LABEL_BODY).any()
    np.testing.assert_array_equal(fg, tri >= 0)
    np.testing.assert_array_equal(depth[fg], np.rint(z_ref[fg]).astype(np.uint16))
    assert (depth[~fg] > z_ref[fg].max()).all()  # the wall is behind the hand


def test_mesh_dataset_reproduces_byte_for_byte(tmp_path):
    a = generate_dataset(tmp_path / "a", 4, seed=7, kind="crops", image_size=64, renderer="mesh", progress=False)
    b = generate_dataset(tmp_path / "b", 4, seed=7, kind="crops", image_size=64, renderer="mesh", progress=False)
    for sub in ("images", "depth", "mask"):
        _, mismatch, errors = filecmp.cmpfiles(a / sub, b / sub, [f"{i:06d}.png" for i in range(4)],
                                                   shallow=False)
        assert not mismatch and not errors
    assert filecmp.cmp(a / "instances.parquet", b / "instances.parquet", shallow=False)
    _, capsule = render_sample(7, 0, "crops", 64)
    _, mesh = render_sample(7, 0, "crops", 64, renderer="mesh")
    np.testing.assert_array_equal(mesh.hands[0].kp3d, capsule.hands[0].kp3d)  # same pose and camera
    assert not np.array_equal(mesh.rgb, capsule.rgb)


def test_unknown_renderer_is_refused(tmp_path):
    with pytest.raises(ValueError, match="renderer"):
        generate_dataset(tmp_path / "x", 2, renderer="raytrace", progress=False)
    assert not (tmp_path / "x").exists()
