"""Oxford Hands converter on tiny annotation .mat files in the published layout (a cell of structs)."""

import csv

import cv2
import numpy as np
import pytest
import scipy.io

from data_tools.convert import ConversionError, create_converter, run_conversion
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset

W, H = 100, 80
# corners a, b, c, d as Matlab 1-based [y, x]
SQUARE = [[11, 21], [11, 61], [51, 61], [51, 21]]  # 0-based extent [20, 10, 60, 50], 1600 px^2: big
EDGE = [[61, 91], [66, 101.8], [76, 96], [71, 85.2]]  # x1 = 100.8 (0-based), 0.8 px outside: clipped to 100
DIAMOND = [[21.5, 31], [31, 41], [41.5, 31], [31, 21]]  # rotated, 400 px^2: difficult


def _cell(hands, side_field=None):
    """1xN cell of 1x1 structs with fields a-d (+ ``side_field`` holding 'L'/'R')."""
    names = ["a", "b", "c", "d"] + ([side_field] if side_field else [])
    cell = np.empty((1, len(hands)), dtype=object)
    for k, (corners, side) in enumerate(hands):
        s = np.zeros((1, 1), dtype=[(n, "O") for n in names])
        for n, yx in zip("abcd", corners):
            s[0, 0][n] = np.array([yx], np.float64)
        if side_field:
            s[0, 0][side_field] = side
        cell[0, k] = s
    return cell


def make_oxford(root, bad=False):
    """hand_dataset/ with VOC2007_1 (train, side field), Buffy_1 (val, no side field), VOC2010_5 (test, no hands)."""
    edge = [[61, 91], [66, 111.0], [76, 96], [71, 85.2]] if bad else EDGE
    files = {
        "training_dataset/training_data/VOC2007_1": _cell([(SQUARE, "R"), (edge, "L")], side_field="side"),
        "validation_dataset/validation_data/Buffy_1": _cell([(DIAMOND, None)]),
        "test_dataset/test_data/VOC2010_5": np.empty((1, 0), dtype=object),
    }
    for rel, boxes in files.items():
        folder, stem = (root / "hand_dataset" / rel).parent, rel.rsplit("/", 1)[1]
        (folder / "images").mkdir(parents=True)
        (folder / "annotations").mkdir()
        cv2.imwrite(str(folder / "images" / f"{stem}.jpg"), np.full((H, W, 3), 90, np.uint8))
        scipy.io.savemat(folder / "annotations" / f"{stem}.mat", {"boxes": boxes})
    return root


def test_fixture_has_the_published_layout(tmp_path):
    src = make_oxford(tmp_path)
    boxes = scipy.io.loadmat(src / "hand_dataset/training_dataset/training_data/annotations/VOC2007_1.mat")["boxes"]
    assert boxes.shape == (1, 2) and boxes.dtype == object
    hand = boxes[0][1][0, 0]
    assert hand.dtype.names == ("a", "b", "c", "d", "side") and hand["a"].shape == (1, 2) and hand["side"][0] == "L"


def test_converts_exact_values_and_validates(tmp_path):
    src = make_oxford(tmp_path / "raw")
    summary = run_conversion(create_converter("oxford"), src, tmp_path / "out", progress=False)
    assert (summary.written, summary.skipped) == (3, 0)
    ds = read_dataset(tmp_path / "out")
    samples = ds.samples.to_pylist()
    assert [(s["sample_id"], s["split"]) for s in samples] == [
        ("oxford/train/VOC2007_1", "train"), ("oxford/val/Buffy_1", "val"), ("oxford/test/VOC2010_5", "test")]
    assert samples[1]["image_path"] == "hand_dataset/validation_dataset/validation_data/images/Buffy_1.jpg"
    assert (samples[0]["image_width"], samples[0]["image_height"]) == (W, H)
    inst = ds.instances.to_pylist()
    assert [(i["sample_id"], i["instance_id"], i["hand_side"], i["side_source"], i["is_difficult"]) for i in inst] == [
        ("oxford/train/VOC2007_1", 0, "right", "annotation", False),
        ("oxford/train/VOC2007_1", 1, "left", "annotation", True),
        ("oxford/val/Buffy_1", 0, "unknown", "none", True)]
    obb = ds.array("instances", "obb")
    assert np.allclose(obb[0], [[20, 10], [60, 10], [60, 50], [20, 50]])  # [y, x] 1-based -> (x, y) 0-based
    assert np.allclose(obb[1], [[90, 60], [100.8, 65], [95, 75], [84.2, 70]], atol=1e-5)  # obb itself unclipped
    assert np.allclose(obb[2], [[30, 20.5], [40, 30], [30, 40.5], [20, 30]])
    boxes = ds.array("instances", "bbox_xyxy")
    assert np.allclose(boxes, [[20, 10, 60, 50], [84.2, 60, 100, 75], [20, 20.5, 40, 40.5]], atol=1e-5)
    assert {i["bbox_source"] for i in inst} == {"obb_extent"}
    assert ds.manifest["splits"] == {"test": 1, "train": 1, "val": 1}
    assert len(ds.manifest["source_files_sha256"]) == 3
    assert ds.manifest["annotation_folders"] == {"train": "annotations", "val": "annotations", "test": "annotations"}
    assert validate_dataset(tmp_path / "out") == []


def test_src_may_be_hand_dataset_itself(tmp_path):
    src = make_oxford(tmp_path / "raw") / "hand_dataset"
    run_conversion(create_converter("oxford"), src, tmp_path / "out", splits=["val"], progress=False)
    ds = read_dataset(tmp_path / "out")
    assert ds.samples.column("image_path").to_pylist() == ["validation_dataset/validation_data/images/Buffy_1.jpg"]
    assert validate_dataset(tmp_path / "out") == []


def test_box_outside_image_named_and_skip_writes_the_rest(tmp_path):
    src = make_oxford(tmp_path / "raw", bad=True)
    with pytest.raises(ConversionError, match=r"VOC2007_1.mat: record VOC2007_1/boxes\{2\}: field bbox"):
        run_conversion(create_converter("oxford"), src, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    summary = run_conversion(create_converter("oxford"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (2, 1)
    rows = list(csv.DictReader((tmp_path / "out" / "errors.csv").read_text().splitlines()))
    assert [(r["record"], r["field"]) for r in rows] == [("VOC2007_1/boxes{2}", "bbox")]
    assert rows[0]["file"].endswith("annotations/VOC2007_1.mat")
    assert validate_dataset(tmp_path / "out") == []


def test_damaged_mat_file_is_named_and_skipped(tmp_path):
    """scipy raises TypeError (not a MatReadError) for a damaged element tag: still a named error."""
    src = make_oxford(tmp_path / "raw")
    path = src / "hand_dataset/validation_dataset/validation_data/annotations/Buffy_1.mat"
    data = bytearray(path.read_bytes())
    data[128:132] = (100).to_bytes(4, "little")  # the first element's type: not miMATRIX
    path.write_bytes(bytes(data))
    with pytest.raises(ConversionError, match=r"Buffy_1.mat: record Buffy_1: field boxes: unreadable annotation"):
        run_conversion(create_converter("oxford"), src, tmp_path / "out", progress=False)
    summary = run_conversion(create_converter("oxford"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (2, 1)
