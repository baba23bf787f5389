"""Synthetic RGB-D hand generator: determinism, geometry, labels and schema of the written folders."""

from __future__ import annotations

import filecmp

import cv2
import numpy as np
import pytest

from handkit.data import schema
from handkit.data.synth import GESTURE_NAMES, GESTURES, generate_dataset, render_sample
from handkit.data.synth.render import VISIBILITY_TOL_MM, joint_radii
from handkit.hand import kinematics as hm
from handkit.hand.gestures import PAPER_B_GESTURES, sample_articulation
from handkit.skeleton import BODY_FORMAT, BODY_KEYPOINT_NAMES, HAND_BONES, bone_vectors

N_CROPS, N_SCENES = 12, 8
LABEL = {"left": 2, "right": 3}


@pytest.fixture(scope="module")
def crops(tmp_path_factory):
    return schema.read_dataset(
        generate_dataset(
            tmp_path_factory.mktemp("c") / "crops",
            N_CROPS,
            seed=3,
            kind="crops",
            image_size=128,
            progress=False,
        )
    )


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    return schema.read_dataset(
        generate_dataset(
            tmp_path_factory.mktemp("s") / "scenes",
            N_SCENES,
            seed=3,
            kind="scenes",
            image_size=160,
            progress=False,
        )
    )


def _hands(ds):
    return (
        ds.instances.column("sample_id").to_pylist(),
        ds.array("instances", "kp2d"),
        ds.array("instances", "kp3d"),
        ds.array("instances", "kp2d_state"),
    )


def _samples_by_id(ds):
    ids = ds.samples.column("sample_id").to_pylist()
    return {sid: i for i, sid in enumerate(ids)}


def test_determinism_and_independence_of_n(tmp_path):
    a = generate_dataset(tmp_path / "a", 4, seed=7, image_size=96, progress=False)
    b = generate_dataset(tmp_path / "b", 4, seed=7, image_size=96, progress=False)
    c = generate_dataset(tmp_path / "c", 2, seed=7, image_size=96, progress=False)
    d = generate_dataset(tmp_path / "d", 2, seed=8, image_size=96, progress=False)
    for name in ("samples.parquet", "instances.parquet", "manifest.json"):
        assert filecmp.cmp(a / name, b / name, shallow=False)
    for sub in ("images", "depth", "mask"):
        for i in range(4):
            assert filecmp.cmp(a / sub / f"{i:06d}.png", b / sub / f"{i:06d}.png", shallow=False)
        for i in range(2):
            assert filecmp.cmp(a / sub / f"{i:06d}.png", c / sub / f"{i:06d}.png", shallow=False)
    da, dc = schema.read_dataset(a), schema.read_dataset(c)
    np.testing.assert_array_equal(da.array("instances", "kp3d")[:2], dc.array("instances", "kp3d"))
    assert not filecmp.cmp(a / "images/000000.png", d / "images/000000.png", shallow=False)


def test_schema_dtypes_and_paths(crops, scenes):
    for ds, kind in ((crops, "crops"), (scenes, "scenes")):
        assert ds.manifest["dataset"] == f"synth_{kind}" and ds.manifest["image_root"] == "."
        for table in ("samples", "instances") + (("bodies",) if kind == "scenes" else ()):
            assert getattr(ds, table).schema.equals(schema.arrow_schema(table), check_metadata=False)
        assert sum(ds.manifest["splits"].values()) == ds.samples.num_rows
        assert set(ds.samples.column("split").to_pylist()) <= {"train", "val", "test"}
        assert set(ds.samples.column("depth_encoding").to_pylist()) == {"uint16_mm"}
        for col in ("image_path", "depth_path", "mask_path"):
            for rel in ds.samples.column(col).to_pylist():
                assert not rel.startswith("/") and ds.resolve(rel).is_file()
        np.testing.assert_array_equal(ds.array("samples", "K"), ds.array("samples", "K_depth"))
        assert np.all(ds.array("samples", "T_depth_to_color") == np.eye(4))
        inst = ds.instances.to_pandas()
        assert set(inst.side_source) == {"synthetic"} and set(inst.bbox_source) == {"synthetic"}
        assert set(inst.gesture) <= set(GESTURE_NAMES)
        assert set(ds.samples.column("gesture_vocab").to_pylist()) == {"synth_asl_approx"}
    assert crops.bodies is None
    assert crops.samples.column("gesture").to_pylist() == crops.instances.column("gesture").to_pylist()


def test_kp2d_is_projection_of_kp3d(crops, scenes):
    for ds in (crops, scenes):
        ids, kp2d, kp3d, _ = _hands(ds)
        K = ds.array("samples", "K")[[_samples_by_id(ds)[s] for s in ids]]
        u = K[:, None, 0, 0] * kp3d[..., 0] / kp3d[..., 2] + K[:, None, 0, 2]
        v = K[:, None, 1, 1] * kp3d[..., 1] / kp3d[..., 2] + K[:, None, 1, 2]
        np.testing.assert_allclose(kp2d, np.stack([u, v], -1), atol=1e-3)
        assert (kp3d[..., 2] > 0).all()


def test_boxes_inside_image_and_contain_visible_joints(crops, scenes):
    for ds in (crops, scenes):
        ids, kp2d, _, state = _hands(ds)
        boxes = ds.array("instances", "bbox_xyxy")
        rows = [_samples_by_id(ds)[s] for s in ids]
        w = ds.array("samples", "image_width")[rows]
        h = ds.array("samples", "image_height")[rows]
        assert (boxes[:, 0] >= 0).all() and (boxes[:, 1] >= 0).all()
        assert (boxes[:, 2] <= w).all() and (boxes[:, 3] <= h).all()
        assert (boxes[:, 2] > boxes[:, 0]).all() and (boxes[:, 3] > boxes[:, 1]).all()
        vis = state == 2
        assert vis.any(1).all()
        for b, p, m in zip(boxes, kp2d, vis):
            q = p[m]
            assert (q[:, 0] >= b[0] - 0.5).all() and (q[:, 0] <= b[2] + 1e-3).all()
            assert (q[:, 1] >= b[1] - 0.5).all() and (q[:, 1] <= b[3] + 1e-3).all()


def test_crops_fill_the_image(crops):
    boxes = crops.array("instances", "bbox_xyxy")
    side = np.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1])
    assert (side > 0.35 * 128).all()


def test_bone_lengths_and_joint_limits(crops, scenes):
    lo, hi = hm.bone_length_range()
    for ds in (crops, scenes):
        lengths = np.linalg.norm(bone_vectors(ds.array("instances", "kp3d")), axis=-1)
        assert (lengths >= lo - 1e-3).all() and (lengths <= hi + 1e-3).all()
    nominal, _ = hm.forward_kinematics(np.zeros((5, 4)))
    assert 30 < np.linalg.norm(nominal[6] - nominal[5]) < 45  # index MCP-PIP
    assert 80 < np.linalg.norm(nominal[9] - nominal[0]) < 100  # wrist - middle MCP
    rng = np.random.default_rng(0)
    for _ in range(200):
        _, ang = sample_articulation(rng, noise_scale=4.0)
        assert (ang >= hm.JOINT_LIMITS[..., 0]).all() and (ang <= hm.JOINT_LIMITS[..., 1]).all()
    for name in PAPER_B_GESTURES:
        assert name in GESTURES
        g = GESTURES[name]
        assert (g >= hm.JOINT_LIMITS[..., 0]).all() and (g <= hm.JOINT_LIMITS[..., 1]).all()


def test_fk_vectorised_and_left_is_mirror():
    rng = np.random.default_rng(1)
    ang = np.stack([sample_articulation(rng)[1] for _ in range(6)])
    scale = rng.uniform(*hm.SCALE_RANGE, 6)
    right, frames_r = hm.forward_kinematics(ang, scale, "right")
    left, _ = hm.forward_kinematics(ang, scale, "left")
    assert right.shape == (6, 21, 3) and frames_r.shape == (6, 5, 3, 3, 3)
    np.testing.assert_allclose(hm.forward_kinematics(ang[2], scale[2])[0], right[2])
    np.testing.assert_allclose(left, right * [-1, 1, 1])
    normal = np.array([0.0, 0.0, 1.0])  # palmar normal of the hand frame, kept by the mirror
    for joints, sign in ((right, 1), (left, -1)):
        chir = np.cross(joints[:, 5] - joints[:, 0], joints[:, 17] - joints[:, 0]) @ normal
        assert (np.sign(chir) == sign).all()
    assert bone_vectors(right).shape == (6, len(HAND_BONES), 3)


def test_camera_frame_chirality(crops, scenes):
    # wrist, thumb CMC, index and little MCP are rigid in the palm: their triple product keeps its
    # sign under rotation and articulation and flips only under the mirror
    for ds in (crops, scenes):
        kp3d = ds.array("instances", "kp3d")
        sides = np.array(ds.instances.column("hand_side").to_pylist())
        e1, e2, e3 = (kp3d[:, j] - kp3d[:, 0] for j in (5, 17, 1))
        sign = np.sign(np.einsum("ij,ij->i", np.cross(e1, e2), e3))
        assert (sign[sides == "right"] > 0).all() and (sign[sides == "left"] < 0).all()


def test_scenes_two_hands_and_bodies(scenes):
    inst = scenes.instances.to_pandas()
    sides = inst.groupby("sample_id").hand_side.apply(sorted).tolist()
    assert len(sides) == N_SCENES and all(s == ["left", "right"] for s in sides)
    bodies = scenes.bodies.to_pandas()
    assert len(bodies) == N_SCENES and set(bodies.format) == {BODY_FORMAT}
    by_id = {int(b.body_id): b for b in bodies.itertuples()}
    for row in inst.itertuples():
        body = by_id[int(row.body_id)]
        assert body.sample_id == row.sample_id
        kp3d_body = np.asarray(body.kp3d).reshape(len(BODY_KEYPOINT_NAMES), 3)
        assert len(body.kp2d_state) == len(BODY_KEYPOINT_NAMES)
        wrist = BODY_KEYPOINT_NAMES.index(f"{row.hand_side}_wrist")
        np.testing.assert_allclose(np.asarray(row.kp3d).reshape(21, 3)[0], kp3d_body[wrist], atol=1e-2)
    assert scenes.samples.column("gesture").null_count == N_SCENES


def test_masks_match_sides_and_depth_matches_kp3d(crops, scenes):
    for ds in (crops, scenes):
        rows = _samples_by_id(ds)
        ids, kp2d, kp3d, state = _hands(ds)
        sides = ds.instances.column("hand_side").to_pylist()
        boxes = ds.array("instances", "bbox_xyxy")
        radius = joint_radii(hm.SCALE_RANGE[1]) + VISIBILITY_TOL_MM + 1.0
        for k, sid in enumerate(ids):
            i = rows[sid]
            mask = cv2.imread(
                str(ds.resolve(ds.samples.column("mask_path")[i].as_py())), cv2.IMREAD_UNCHANGED
            )
            depth = cv2.imread(
                str(ds.resolve(ds.samples.column("depth_path")[i].as_py())), cv2.IMREAD_UNCHANGED
            )
            assert mask.dtype == np.uint8 and depth.dtype == np.uint16 and (depth > 0).all()
            assert set(np.unique(mask)) <= {0, 1, 2, 3}
            own = mask == LABEL[sides[k]]
            ys, xs = np.nonzero(own)
            np.testing.assert_allclose(
                [xs.min() - 0.5, ys.min() - 0.5, xs.max() + 0.5, ys.max() + 0.5], boxes[k], atol=0.51
            )
            vis = np.flatnonzero(state[k] == 2)
            uv = np.rint(kp2d[k, vis]).astype(int)
            assert own[uv[:, 1], uv[:, 0]].all()
            d = depth[uv[:, 1], uv[:, 0]].astype(float)
            z = kp3d[k, vis, 2]
            assert (d <= z + VISIBILITY_TOL_MM + 1.0).all() and (d >= z - radius[vis]).all()
        if ds is crops:
            present = [
                set(np.unique(cv2.imread(str(ds.resolve(p)), cv2.IMREAD_UNCHANGED))) & {2, 3}
                for p in ds.samples.column("mask_path").to_pylist()
            ]
            assert present == [{LABEL[s]} for s in sides]


def test_render_sample_matches_written_dataset(crops):
    split, frame = render_sample(3, 0, "crops", 128)
    assert split == crops.samples.column("split")[0].as_py()
    np.testing.assert_allclose(frame.hands[0].kp3d, crops.array("instances", "kp3d")[0], atol=1e-3)
    with pytest.raises(ValueError):
        render_sample(3, 0, "video", 128)


def test_max_tilt_limits_views_to_upright_palm_or_back():
    """With max_tilt_deg the palm normal stays near the optical axis and the fingers point up."""
    tilts, ups = [], []
    for i in range(40):
        _, frame = render_sample(5, i, "crops", 64, max_tilt_deg=30)
        kp = frame.hands[0].kp3d
        sign = 1.0 if frame.hands[0].side == "right" else -1.0
        n = sign * np.cross(kp[5] - kp[0], kp[17] - kp[0])
        n /= np.linalg.norm(n)
        tilts.append(np.degrees(np.arccos(abs(n[2]))))
        d = kp[9] - kp[0]
        ups.append(np.degrees(np.arctan2(abs(d[0]), -d[1])) if d[1] < 0 else 180.0)
    # palm plane from joints 0/5/17 and finger bending add slack to the 30 deg cone
    assert max(tilts) < 30 + 25, tilts
    assert max(ups) < 30 + 30, ups
    _, free = render_sample(5, 0, "crops", 64)
    assert free.hands[0].kp3d.shape == (21, 3)
