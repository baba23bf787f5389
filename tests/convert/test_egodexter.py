"""EgoDexter converter on a tiny fixture in the published text layout (depth-camera 3D, no flip)."""

import csv
import json

import cv2
import numpy as np
import pytest

from data_tools.convert import ConversionError, create_converter, run_conversion
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset

K_COLOR = np.array([[617.173, 0, 315.453], [0, 617.173, 242.259], [0, 0, 1]])
K_DEPTH_SR300 = np.array([[475.62, 0, 311.125], [0, 475.62, 245.965], [0, 0, 1]])
RT = np.array([[1.0000, 0.00090442, -0.0074, 20.2365], [-0.00071933, 0.9997, 0.0248, 1.2846],
               [0.0075, -0.0248, 0.9997, 5.7360]])
TIPS = [4, 8, 12, 16, 20]
# canonical tips (mm, colour camera frame); None = missing ("0, 0, 0" / "-0, 0, -0" / empty fields)
FRAMES = {
    ("Desk", 0): [[-40, -30, 400], [-10, -50, 410], [10, -55, 420], [30, -45, 415], [50, -30, 405]],
    ("Desk", 1): [None, [0, -20, 390], [15, -25, 395], None, None],
    ("Fruits", 0): [None] * 5,
    ("Fruits", 1): [[60, 20, 450], [80, 0, 460], [95, 5, 470], [105, 15, 465], [115, 30, 455]],
}
MISSING_3D = {0: "0, 0, 0", 3: "-0, 0, -0", 4: " , , "}  # by tip; others "0, 0, 0"


def _depth_values(tip):
    """Colour-frame tip -> (depth-frame 3D mm, depth px 2D through the SR300 K)."""
    T = np.vstack([RT, [0, 0, 0, 1]])
    depth = (np.linalg.inv(T) @ np.append(tip, 1.0))[:3]
    uvw = K_DEPTH_SR300 @ depth
    return depth, uvw[:2] / uvw[2]


def make_egodexter(root, bad_line=None):
    for seq in ("Desk", "Fruits"):
        folder = root / "data" / seq
        for sub in ("color", "depth", "color_on_depth"):
            (folder / sub).mkdir(parents=True)
        lines3d, lines2d = [], []
        for (s, i), tips in FRAMES.items():
            if s != seq:
                continue
            e3, e2 = [], []
            for k, tip in enumerate(tips):
                if tip is None:
                    e3.append(MISSING_3D.get(k, "0, 0, 0"))
                    e2.append("-1, -1")
                else:
                    xyz, uv = _depth_values(np.array(tip, float))
                    e3.append(", ".join(f"{v:.6f}" for v in xyz))
                    e2.append(", ".join(f"{v:.6f}" for v in uv))
            lines3d.append("; ".join(e3) + ";")
            lines2d.append("; ".join(e2) + ";")
            n = i + 1  # 1-based names: the converter pairs frames by sorted position
            cv2.imwrite(str(folder / "color" / f"image_{n:05d}_color.png"), np.full((480, 640, 3), 80, np.uint8))
            cv2.imwrite(str(folder / "depth" / f"image_{n:05d}_depth.png"), np.full((480, 640), 500, np.uint16))
            cv2.imwrite(str(folder / "color_on_depth" / f"image_{n:05d}_color_on_depth.png"),
                        np.full((480, 640, 3), 60, np.uint8))
        if bad_line is not None and bad_line[0] == seq:
            lines3d[bad_line[1]] = "1, 2, 3; 4, 5, abc; 7, 8, 9; 1, 1, 1; 2, 2, 2;"
        (folder / "annotation.txt_3D.txt").write_text("\n".join(lines3d) + "\n")
        (folder / "annotation.txt").write_text("\n".join(lines2d) + "\n")
    return root


def test_converts_exact_values_and_validates(tmp_path):
    src = make_egodexter(tmp_path / "EgoDexter")
    summary = run_conversion(create_converter("egodexter"), src, tmp_path / "out", progress=False)
    assert (summary.written, summary.skipped) == (4, 0)
    ds = read_dataset(tmp_path / "out")
    assert ds.samples.column("sample_id").to_pylist() == [
        "egodexter/Desk/00000", "egodexter/Desk/00001", "egodexter/Fruits/00000", "egodexter/Fruits/00001"]
    assert ds.manifest["splits"] == {"test": 4}
    assert ds.samples.column("image_path").to_pylist()[1] == "data/Desk/color/image_00002_color.png"
    assert ds.samples.column("depth_path").to_pylist()[1] == "data/Desk/depth/image_00002_depth.png"
    assert set(ds.samples.column("depth_encoding").to_pylist()) == {"uint16_mm"}
    assert ds.samples.column("K_depth").null_count == 4
    inst_ids = ds.instances.column("sample_id").to_pylist()
    assert inst_ids == ["egodexter/Desk/00000", "egodexter/Desk/00001", "egodexter/Fruits/00001"]
    assert set(ds.instances.column("hand_side").to_pylist()) == {"left"}
    kp3d, kp2d = ds.array("instances", "kp3d"), ds.array("instances", "kp2d")
    for row, key in enumerate([("Desk", 0), ("Desk", 1), ("Fruits", 1)]):
        expected = np.zeros(21, np.uint8)
        for k, tip in enumerate(FRAMES[key]):
            if tip is not None:
                expected[TIPS[k]] = 3
                assert np.allclose(kp3d[row, TIPS[k]], tip, atol=1e-3)
                uvw = K_COLOR @ np.array(tip, float)
                assert np.allclose(kp2d[row, TIPS[k]], uvw[:2] / uvw[2], atol=1e-3)
        assert (ds.array("instances", "kp3d_state")[row] == expected).all()
        assert (ds.array("instances", "kp2d_state")[row] == expected).all()
    uv = kp2d[0, TIPS]
    lo, hi = uv.min(0), uv.max(0)
    m = max(20.0, 0.25 * (hi - lo).max())
    assert np.allclose(ds.array("instances", "bbox_xyxy")[0], np.concatenate([lo - m, hi + m]), atol=1e-3)
    extra = json.loads(ds.samples.column("extra")[1].as_py())
    assert extra["tips3d_depth_mm"][0] == [0.0, 0.0, 0.0] and extra["tips3d_depth_mm"][3] == [-0.0, 0.0, -0.0]
    assert extra["tips3d_depth_mm"][4] == [None, None, None] and extra["tips2d_depth_px"][0] == [-1.0, -1.0]
    assert extra["color_on_depth_path"] == "data/Desk/color_on_depth/image_00002_color_on_depth.png"
    assert ds.manifest["depth_2d_vs_3d_median_px"] < 1e-3  # the fixture uses the assumed SR300 K
    assert validate_dataset(tmp_path / "out") == []


def test_bad_record_named_and_skip_writes_the_rest(tmp_path):
    src = make_egodexter(tmp_path / "raw", bad_line=("Fruits", 1))
    with pytest.raises(ConversionError, match=r"annotation.txt_3D.txt: record 1: field 3D: tip 1: 'abc'"):
        run_conversion(create_converter("egodexter"), src, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    summary = run_conversion(create_converter("egodexter"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (3, 1)
    rows = list(csv.DictReader((tmp_path / "out" / "errors.csv").read_text().splitlines()))
    assert [(r["record"], r["field"]) for r in rows] == [("1", "3D")]
    assert rows[0]["file"].endswith("Fruits/annotation.txt_3D.txt")
    assert validate_dataset(tmp_path / "out") == []


def test_non_utf8_annotation_file_is_named(tmp_path):
    src = make_egodexter(tmp_path / "raw")
    path = src / "data" / "Fruits" / "annotation.txt"
    path.write_bytes(b"\xff" + path.read_bytes())
    with pytest.raises(ConversionError, match=r"Fruits/annotation.txt: record -: field 2D: not UTF-8 text \(invalid "
                       r"byte at offset 0\)"):
        run_conversion(create_converter("egodexter"), src, tmp_path / "out", progress=False)
