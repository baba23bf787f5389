"""Dexter+Object converter on a tiny fixture in the published text layout (x/y-negated file frame)."""

import csv
import json

import cv2
import numpy as np
import pytest

from data_tools.convert import ConversionError, create_converter, run_conversion
from data_tools.convert.dexter_object import DexterObject
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset

K_COLOR = np.array([[587.45209, 0, 325], [0, 600.67456, 249], [0, 0, 1]])
K_DEPTH = np.array([[224.502, 0, 160], [0, 230.494, 120], [0, 0, 1]])
RT = np.array([[0.9999, 0.0034, 0.0161, 19.0473], [-0.0033, 1.0000, -0.0079, -1.8514],
               [-0.0162, 0.0079, 0.9998, -4.7501]])
TIPS = [4, 8, 12, 16, 20]
# canonical tips (mm, colour camera frame) per (sequence, frame); None = missing marker
FRAMES = {
    ("Grasp1", 0): [[-40, -30, 400], [-10, -50, 410], [10, -55, 420], [30, -45, 415], [50, -30, 405]],
    ("Grasp1", 1): [[-20, 10, 380], [0, -20, 390], [15, -25, 395], None, None],
    ("Grasp1", 2): [None] * 5,
    ("Rotate", 0): [[60, 20, 450], [80, 0, 460], [95, 5, 470], [105, 15, 465], [115, 30, 455]],
    ("Rotate", 1): [None, [-60, 40, 500], None, None, None],
}
EXT = {"Grasp1": "bmp", "Rotate": "png"}


def _file_values(tip):
    """Colour-frame tip -> (file-frame 3D with x, y negated, depth px 2D)."""
    T = np.vstack([RT, [0, 0, 0, 1]])
    depth = (np.linalg.inv(T) @ np.append(tip, 1.0))[:3]
    uvw = K_DEPTH @ depth
    return depth * [-1, -1, 1], uvw[:2] / uvw[2]


def make_dexter_object(root, bad_line=None):
    for seq, ext in EXT.items():
        folder = root / "data" / seq
        for sub in ("color", "depth", "annotations"):
            (folder / sub).mkdir(parents=True)
        lines3d, lines2d = [], []
        for (s, i), tips in FRAMES.items():
            if s != seq:
                continue
            e3, e2 = [], []
            for tip in tips:
                if tip is None:
                    e3.append("0, 0, 32001")
                    e2.append("0, 0")
                else:
                    xyz, uv = _file_values(np.array(tip, float))
                    e3.append(", ".join(f"{v:.6f}" for v in xyz))
                    e2.append(", ".join(f"{v:.6f}" for v in uv))
            lines3d.append(";".join(e3) + "; 12.5, 3.0, 300.0; 1, 2, 3")  # object entries follow
            lines2d.append(";".join(e2) + ";100, 100")
            cv2.imwrite(str(folder / "color" / f"{i:05d}.{ext}"), np.full((480, 640, 3), 80, np.uint8))
            cv2.imwrite(str(folder / "depth" / f"{i:05d}.png"), np.full((240, 320), 500, np.uint16))
        if bad_line is not None and bad_line[0] == seq:
            lines3d[bad_line[1]] = "1, 2, 3; 4, 5, 6; 7, 8, 9; 1, 1, 1"
        (folder / "annotations" / f"{seq}3D.txt").write_text("\n".join(lines3d) + "\n")
        (folder / "annotations" / f"{seq}2D.txt").write_text("\n".join(lines2d) + "\n")
    return root


def test_converts_exact_values_and_validates(tmp_path):
    src = make_dexter_object(tmp_path / "dexter+object")
    summary = run_conversion(create_converter("dexter_object"), src, tmp_path / "out", progress=False)
    assert (summary.written, summary.skipped) == (5, 0)
    ds = read_dataset(tmp_path / "out")
    assert ds.samples.column("sample_id").to_pylist() == [
        "dexter_object/Grasp1/00000", "dexter_object/Grasp1/00001", "dexter_object/Grasp1/00002",
        "dexter_object/Rotate/00000", "dexter_object/Rotate/00001"]
    assert ds.manifest["splits"] == {"test": 5}
    assert ds.samples.column("image_path").to_pylist()[2:4] == ["data/Grasp1/color/00002.bmp",
                                                                "data/Rotate/color/00000.png"]
    assert set(ds.samples.column("depth_encoding").to_pylist()) == {"uint16_mm"}
    assert ds.samples.column("depth_width").to_pylist()[0] == 320
    inst_ids = ds.instances.column("sample_id").to_pylist()
    assert "dexter_object/Grasp1/00002" not in inst_ids and len(inst_ids) == 4  # no tip -> no instance
    assert set(ds.instances.column("hand_side").to_pylist()) == {"left"}
    kp3d, kp2d = ds.array("instances", "kp3d"), ds.array("instances", "kp2d")
    state = ds.array("instances", "kp3d_state")
    for row, key in enumerate([("Grasp1", 0), ("Grasp1", 1), ("Rotate", 0), ("Rotate", 1)]):
        expected = np.zeros(21, np.uint8)
        for k, tip in enumerate(FRAMES[key]):
            if tip is not None:
                expected[TIPS[k]] = 3
                assert np.allclose(kp3d[row, TIPS[k]], tip, atol=1e-3)
                uvw = K_COLOR @ np.array(tip, float)
                assert np.allclose(kp2d[row, TIPS[k]], uvw[:2] / uvw[2], atol=1e-3)
        assert (state[row] == expected).all() and (ds.array("instances", "kp2d_state")[row] == expected).all()
        assert np.isnan(kp3d[row][expected == 0]).all()
    # box: tip extent grown by max(20 px, 0.25 x longer side), clipped to the image
    uv = kp2d[0, TIPS]
    lo, hi = uv.min(0), uv.max(0)
    m = max(20.0, 0.25 * (hi - lo).max())
    assert np.allclose(ds.array("instances", "bbox_xyxy")[0], np.concatenate([lo - m, hi + m]), atol=1e-3)
    assert np.allclose(ds.array("instances", "bbox_xyxy")[3][2:] - ds.array("instances", "bbox_xyxy")[3][:2], 40)
    extra = json.loads(ds.samples.column("extra")[1].as_py())
    assert extra["tips3d_file_mm"][3] == [0.0, 0.0, 32001.0] and extra["xy_negated"] is True
    assert np.allclose(extra["tips2d_depth_px"][0], _file_values(np.array(FRAMES[("Grasp1", 1)][0], float))[1])
    check = ds.manifest["depth_2d_vs_3d_median_px"]
    assert check["x_y_negated"] < 1e-3 and check["as_stored"] > 10  # the fixture follows the negated reading
    assert len(ds.manifest["source_files_sha256"]) == 4
    assert validate_dataset(tmp_path / "out") == []


def test_as_stored_reading_applies_rt_without_flip(tmp_path):
    src = make_dexter_object(tmp_path / "raw")
    rec = DexterObject(flip_xy=False).convert(src.resolve(), ["Rotate", 0])
    file_xyz = _file_values(np.array(FRAMES[("Rotate", 0)][0], float))[0]
    assert np.allclose(rec.instances[0]["kp3d"][4], RT[:, :3] @ file_xyz + RT[:, 3], atol=1e-6)


def test_bad_record_named_and_skip_writes_the_rest(tmp_path):
    src = make_dexter_object(tmp_path / "raw", bad_line=("Grasp1", 1))
    with pytest.raises(ConversionError, match=r"Grasp13D.txt: record 1: field 3D: 4 entries"):
        run_conversion(create_converter("dexter_object"), src, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    summary = run_conversion(create_converter("dexter_object"), src, tmp_path / "out", on_error="skip",
                             progress=False)
    assert (summary.written, summary.skipped) == (4, 1)
    rows = list(csv.DictReader((tmp_path / "out" / "errors.csv").read_text().splitlines()))
    assert [(r["record"], r["field"]) for r in rows] == [("1", "3D")] and rows[0]["file"].endswith("Grasp13D.txt")
    assert validate_dataset(tmp_path / "out") == []


def test_non_utf8_annotation_file_is_named(tmp_path):
    src = make_dexter_object(tmp_path / "raw")
    path = src / "data" / "Rotate" / "annotations" / "Rotate3D.txt"
    path.write_bytes(path.read_bytes().replace(b"12.5", b"\xb012.5", 1))
    with pytest.raises(ConversionError, match=r"Rotate3D.txt: record -: field 3D: not UTF-8 text"):
        run_conversion(create_converter("dexter_object"), src, tmp_path / "out", progress=False)
