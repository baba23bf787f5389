"""RHD converter on a tiny fixture in the published layout (protocol-2 pickle, RG8 depth, label masks)."""

import csv
import json
import pickle
import zlib

import cv2
import numpy as np
import pytest

from data_tools.convert import ConversionError, create_converter, run_conversion
from data_tools.convert.rhd import RHD, RHD_TO_CANON
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset

K = {("training", 0): [[299.0, 0, 160], [0, 299.0, 160], [0, 0, 1]],
     ("training", 1): [[305.9, 0, 160], [0, 305.9, 160], [0, 0, 1]],
     ("evaluation", 0): [[263.2, 0, 160], [0, 263.2, 160], [0, 0, 1]]}
# visible canonical joints of each (split, id, side); a hand with none is absent
VISIBLE = {("training", 0, "left"): range(0, 21, 2), ("training", 0, "right"): range(5),
           ("training", 1, "left"): [], ("training", 1, "right"): range(21),
           ("evaluation", 0, "left"): range(1, 21), ("evaluation", 0, "right"): []}
# hand pixels drawn into the mask (x0, y0, x1, y1 inclusive) and their label
MASK_BOXES = {("training", 0): [("left", 5, (40, 50, 139, 169)), ("right", 25, (200, 210, 229, 249))],
              ("training", 1): [("right", 33, (100, 60, 180, 140))]}


def canon_kp3d(split, sid, side):
    """(21, 3) mm, canonical order."""
    rng = np.random.default_rng(zlib.crc32(f"{split}/{sid}/{side}".encode()))
    centre = np.array([-60.0 if side == "left" else 60.0, 10.0, 600.0])
    return centre + rng.uniform(-40, 40, (21, 3))


def project(K_, kp3d):
    uvw = kp3d @ np.asarray(K_).T
    return uvw[:, :2] / uvw[:, 2:]


def rhd_rows(canon):
    """Canonical (21, D) -> RHD per-hand row order (the map is its own inverse)."""
    out = np.empty_like(canon)
    out[list(RHD_TO_CANON)] = canon
    return out


def make_rhd(root, bad_uv_at=None):
    """RHD_published_v2 with training 0, 1 and evaluation 0; evaluation 0 has no mask."""
    annos = {}
    for (split, sid), K_ in K.items():
        xyz, uv_vis = [], []
        for side in ("left", "right"):
            kp3d = canon_kp3d(split, sid, side)
            vis = np.zeros(21)
            vis[list(VISIBLE[(split, sid, side)])] = 1
            xyz.append(rhd_rows(kp3d) / 1000.0)
            uv_vis.append(rhd_rows(np.column_stack([project(K_, kp3d), vis])))
        entry = {"xyz": np.concatenate(xyz), "uv_vis": np.concatenate(uv_vis), "K": np.array(K_)}
        if (split, sid) == bad_uv_at:
            entry["uv_vis"] = entry["uv_vis"][:41]
        annos.setdefault(split, {})[sid] = entry
        for sub in ("color", "depth", "mask"):
            (root / split / sub).mkdir(parents=True, exist_ok=True)
        name = f"{sid:05d}.png"
        cv2.imwrite(str(root / split / "color" / name), np.full((320, 320, 3), 120, np.uint8))
        code = round(0.6 / 5.0 * 65535)  # 0.6 m -> R = high byte, G = low byte
        rgb = np.zeros((320, 320, 3), np.uint8)
        rgb[..., 0], rgb[..., 1] = code >> 8, code & 255
        cv2.imwrite(str(root / split / "depth" / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if (split, sid) in MASK_BOXES:
            mask = np.zeros((320, 320), np.uint8)
            mask[:30] = 1  # person pixels count for neither hand
            for _, label, (x0, y0, x1, y1) in MASK_BOXES[(split, sid)]:
                mask[y0:y1 + 1, x0:x1 + 1] = label
            cv2.imwrite(str(root / split / "mask" / name), mask)
    for split, anno in annos.items():
        with open(root / split / f"anno_{split}.pickle", "wb") as f:
            pickle.dump(anno, f, protocol=2)
    return root


def test_converts_exact_values_and_validates(tmp_path):
    src = make_rhd(tmp_path / "RHD_published_v2")
    summary = run_conversion(create_converter("rhd"), src, tmp_path / "out", progress=False)
    assert (summary.written, summary.skipped) == (3, 0)
    ds = read_dataset(tmp_path / "out")
    assert ds.samples.column("sample_id").to_pylist() == ["rhd/training/00000", "rhd/training/00001",
                                                          "rhd/evaluation/00000"]
    assert ds.manifest["splits"] == {"evaluation": 1, "training": 2}
    inst = ds.instances.to_pydict()
    keys = [("training", 0, "left"), ("training", 0, "right"), ("training", 1, "right"), ("evaluation", 0, "left")]
    assert list(zip(inst["sample_id"], inst["instance_id"], inst["hand_side"])) == [
        ("rhd/training/00000", 0, "left"), ("rhd/training/00000", 1, "right"),
        ("rhd/training/00001", 0, "right"), ("rhd/evaluation/00000", 0, "left")]
    assert set(inst["side_source"]) == {"annotation"}
    kp3d, kp2d = ds.array("instances", "kp3d"), ds.array("instances", "kp2d")
    states = ds.array("instances", "kp2d_state")
    Ks = ds.array("samples", "K")
    srow = {"rhd/training/00000": 0, "rhd/training/00001": 1, "rhd/evaluation/00000": 2}
    for i, key in enumerate(keys):
        assert np.allclose(kp3d[i], canon_kp3d(*key), atol=1e-3)  # m -> mm, canonical order
        assert np.allclose(Ks[srow[inst["sample_id"][i]]], K[key[:2]])
        assert np.allclose(kp2d[i], project(K[key[:2]], kp3d[i]), atol=1e-3)  # uv_vis == K xyz
        expected = np.ones(21)
        expected[list(VISIBLE[key])] = 2
        assert (states[i] == expected).all()
    assert (ds.array("instances", "kp3d_state") == states).all()
    # RHD row 1 (left thumb tip) is canonical 4 (thumb_tip); right-hand row 21 + 17 (little tip) is 20
    with open(src / "training" / "anno_training.pickle", "rb") as f:
        anno = pickle.load(f, encoding="latin1")
    assert np.allclose(kp3d[0][4], anno[0]["xyz"][1] * 1000, atol=1e-3)
    assert np.allclose(kp3d[1][20], anno[0]["xyz"][21 + 17] * 1000, atol=1e-3)
    assert inst["bbox_source"] == ["mask_extent", "mask_extent", "mask_extent", "keypoint_extent"]
    boxes = ds.array("instances", "bbox_xyxy")
    # pixel-edge extent of the mask pixels (centres +-0.5)
    assert np.allclose(boxes[:3], [[39.5, 49.5, 139.5, 169.5], [199.5, 209.5, 229.5, 249.5], [99.5, 59.5, 180.5, 140.5]])
    vis = kp2d[3][list(VISIBLE[keys[3]])]
    assert np.allclose(boxes[3], np.concatenate([vis.min(0), vis.max(0)]).clip(0, 320), atol=1e-3)
    samples = ds.samples.to_pydict()
    assert samples["mask_path"] == ["training/mask/00000.png", "training/mask/00001.png", None]
    assert samples["depth_path"][2] == "evaluation/depth/00000.png"
    assert set(samples["depth_encoding"]) == {"rhd_rg8_5m"} and set(samples["image_width"]) == {320}
    assert json.loads(samples["extra"][0]) == {"mask_pixels_left": 100 * 120, "mask_pixels_right": 30 * 40}
    assert ds.manifest["hands"] == "visible" and len(ds.manifest["source_files_sha256"]) == 2
    assert validate_dataset(tmp_path / "out") == []


def test_dominant_hand_option(tmp_path):
    src = make_rhd(tmp_path / "raw")
    run_conversion(RHD(hands="dominant"), src, tmp_path / "out", progress=False)
    inst = read_dataset(tmp_path / "out").instances.to_pydict()
    # training 0: left has more mask pixels; training 1: right only; evaluation 0: no mask, more visible left
    assert list(zip(inst["sample_id"], inst["hand_side"], inst["side_source"])) == [
        ("rhd/training/00000", "left", "mask_pixels"), ("rhd/training/00001", "right", "mask_pixels"),
        ("rhd/evaluation/00000", "left", "visible_count")]
    assert validate_dataset(tmp_path / "out") == []
    # the option is part of the conversion state: switching it rebuilds the same output folder
    summary = run_conversion(RHD(), src, tmp_path / "out", progress=False)
    assert not summary.up_to_date and read_dataset(tmp_path / "out").instances.num_rows == 4
    with pytest.raises(ValueError, match="hands must be one of"):
        RHD(hands="both")


def test_bad_record_named_and_skip_writes_the_rest(tmp_path):
    src = make_rhd(tmp_path / "raw", bad_uv_at=("training", 1))
    with pytest.raises(ConversionError, match=r"anno_training.pickle: record 1: field uv_vis"):
        run_conversion(create_converter("rhd"), src, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    summary = run_conversion(create_converter("rhd"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (2, 1)
    with open(tmp_path / "out" / "errors.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["record"], r["field"]) for r in rows] == [("1", "uv_vis")]
    assert rows[0]["file"].endswith("anno_training.pickle")
    assert validate_dataset(tmp_path / "out") == []
