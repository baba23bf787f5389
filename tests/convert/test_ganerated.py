"""GANerated converter on a tiny fixture in the published layout (one-line comma-separated text files)."""

import csv
import json
import zlib

import cv2
import numpy as np
import pytest

from data_tools.convert import ConversionError, create_converter, run_conversion
from data_tools.convert.ganerated import K_FULL, crop_camera
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset

# (sequence, frame) of the fixture: noObject/0001 is a default validation folder
FRAMES = [("noObject/0001", "0001"), ("noObject/0001", "0002"), ("noObject/0004", "0001"),
          ("withObject/0001", "0001")]


def canon_kp3d(seq, frame):
    """(21, 3) mm in the full-frame camera, canonical order."""
    rng = np.random.default_rng(zlib.crc32(f"{seq}/{frame}".encode()))
    return np.array([20.0, -10.0, 450.0]) + rng.uniform(-50, 50, (21, 3))


def crop_params(kp3d):
    """u_off, v_off, s of a 256x256 crop around the projected joints (a margin of 40 px)."""
    uvw = kp3d @ K_FULL.T
    uv = uvw[:, :2] / uvw[:, 2:]
    lo, size = uv.min(0) - 40, (uv.max(0) - uv.min(0)).max() + 80
    return lo[0], lo[1], 256.0 / size


def line(values):
    return ",".join(f"{v:.6f}" for v in np.ravel(values)) + "\n"


def make_ganerated(root, bad_joint2d_at=None):
    for seq, frame in FRAMES:
        folder = root / "data" / seq
        folder.mkdir(parents=True, exist_ok=True)
        kp3d = canon_kp3d(seq, frame)
        u_off, v_off, s = crop_params(kp3d)
        uvw = kp3d @ K_FULL.T
        joint2d = s * (uvw[:, :2] / uvw[:, 2:] - [u_off, v_off])  # the published crop rule
        if (seq, frame) == bad_joint2d_at:
            joint2d = joint2d[:20]
        norm = (kp3d - kp3d[9]) / np.linalg.norm(kp3d[0] - kp3d[9])
        (folder / f"{frame}_crop_params.txt").write_text(line([u_off, v_off, s]))
        (folder / f"{frame}_joint2D.txt").write_text(line(joint2d))
        (folder / f"{frame}_joint_pos_global.txt").write_text(line(kp3d))
        (folder / f"{frame}_joint_pos.txt").write_text(line(norm))
        cv2.imwrite(str(folder / f"{frame}_color_composed.png"), np.full((256, 256, 3), 80, np.uint8))
    return root


def test_converts_exact_values_and_validates(tmp_path):
    src = make_ganerated(tmp_path / "GANeratedHands_Release")
    summary = run_conversion(create_converter("ganerated"), src, tmp_path / "out", progress=False)
    assert (summary.written, summary.skipped) == (4, 0)
    ds = read_dataset(tmp_path / "out")
    samples = ds.samples.to_pydict()
    assert samples["sample_id"] == [f"ganerated/{seq}/{frame}" for seq, frame in FRAMES]
    assert samples["split"] == ["val", "val", "train", "train"]
    assert ds.manifest["splits"] == {"train": 2, "val": 2}
    assert samples["sequence"] == [seq for seq, _ in FRAMES] and samples["frame_index"] == [1, 2, 1, 1]
    assert samples["image_path"][2] == "data/noObject/0004/0001_color_composed.png"
    assert set(samples["image_width"]) == {256} and set(samples["image_height"]) == {256}
    kp3d, kp2d, Ks = ds.array("instances", "kp3d"), ds.array("instances", "kp2d"), ds.array("samples", "K")
    boxes = ds.array("instances", "bbox_xyxy")
    for i, (seq, frame) in enumerate(FRAMES):
        u_off, v_off, s = crop_params(canon_kp3d(seq, frame))
        assert np.allclose(kp3d[i], canon_kp3d(seq, frame), atol=1e-3)  # mm, identity joint order
        K_crop = np.diag([s, s, 1]) @ [[1, 0, -u_off], [0, 1, -v_off], [0, 0, 1]] @ K_FULL
        assert np.allclose(Ks[i], K_crop, rtol=1e-6) and np.allclose(crop_camera(u_off, v_off, s), K_crop)
        uvw = kp3d[i] @ K_crop.T
        assert np.allclose(kp2d[i], uvw[:, :2] / uvw[:, 2:], atol=1e-3)  # joint2D == K_crop joint_pos_global
        assert np.allclose(boxes[i], np.concatenate([kp2d[i].min(0), kp2d[i].max(0)]), atol=1e-4)
        assert json.loads(samples["extra"][i])["crop_params"] == pytest.approx([u_off, v_off, s], abs=1e-6)
    inst = ds.instances.to_pydict()
    assert set(inst["hand_side"]) == {"left"} and set(inst["side_source"]) == {"dataset_constant"}
    assert set(inst["bbox_source"]) == {"keypoint_extent"}
    assert (ds.array("instances", "kp2d_state") == 3).all() and (ds.array("instances", "kp3d_state") == 3).all()
    assert ds.manifest["val_folders"] == ["noObject/0001", "noObject/0002", "noObject/0003"]
    assert validate_dataset(tmp_path / "out") == []


def test_val_folders_and_split_selection(tmp_path, monkeypatch):
    src = make_ganerated(tmp_path / "raw")
    conv = create_converter("ganerated")
    assert conv.available_splits(src) == ["train", "val"]
    assert conv.items(src, ["val"]) == [["noObject/0001", "0001"], ["noObject/0001", "0002"]]
    monkeypatch.setattr(type(conv), "val_folders", ("withObject/0001",))
    assert conv.items(src, ["val"]) == [["withObject/0001", "0001"]]


def test_bad_record_named_and_skip_writes_the_rest(tmp_path):
    src = make_ganerated(tmp_path / "raw", bad_joint2d_at=("noObject/0004", "0001"))
    with pytest.raises(ConversionError, match=r"0001_joint2D.txt: record noObject/0004/0001: field joint2D: 40 values"):
        run_conversion(create_converter("ganerated"), src, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    summary = run_conversion(create_converter("ganerated"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (3, 1)
    with open(tmp_path / "out" / "errors.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["record"], r["field"]) for r in rows] == [("noObject/0004/0001", "joint2D")]
    assert rows[0]["file"].endswith("data/noObject/0004/0001_joint2D.txt")
    assert validate_dataset(tmp_path / "out") == []


def test_non_utf8_text_file_is_named(tmp_path):
    src = make_ganerated(tmp_path / "raw")
    (src / "data" / "noObject" / "0004" / "0001_joint2D.txt").write_bytes(b"1.0,\xff\xfe2.0\n")
    with pytest.raises(ConversionError, match=r"0001_joint2D.txt: record noObject/0004/0001: field joint2D: not UTF-8 "
                       r"text \(invalid byte at offset 4\)"):
        run_conversion(create_converter("ganerated"), src, tmp_path / "out", progress=False)
    summary = run_conversion(create_converter("ganerated"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (3, 1)
