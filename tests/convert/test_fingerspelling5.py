"""fingerspelling5 converter on a tiny fixture in the published folder layout (labels from folders)."""

import csv
import json

import cv2
import numpy as np
import pytest

from data_tools.convert import ConversionError, create_converter, run_conversion
from data_tools.convert.fingerspelling5 import Fingerspelling5
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset

SIZES = {("A", "a"): (30, 40), ("A", "k"): (32, 41), ("E", "a"): (50, 44), ("E", "k"): (28, 36)}  # (w, h)


def make_fingerspelling5(root, corrupt=None):
    """dataset5/{A,E}/{a,k}/color_0_000{1,2}.png + depth; A's depth 16-bit, E's 8-bit."""
    for (subject, letter), (w, h) in SIZES.items():
        folder = root / "dataset5" / subject / letter
        folder.mkdir(parents=True)
        for n in (1, 2):
            cv2.imwrite(str(folder / f"color_0_{n:04d}.png"), np.full((h, w, 3), 70, np.uint8))
            depth = np.full((h, w), 800, np.uint16) if subject == "A" else np.full((h, w), 8, np.uint8)
            cv2.imwrite(str(folder / f"depth_0_{n:04d}.png"), depth)
    if corrupt:
        (root / "dataset5" / corrupt).write_bytes(b"not a png")
    return root


def test_converts_labels_splits_and_validates(tmp_path):
    src = make_fingerspelling5(tmp_path / "raw")
    summary = run_conversion(create_converter("fingerspelling5"), src, tmp_path / "out", progress=False)
    assert (summary.written, summary.skipped) == (8, 0)
    ds = read_dataset(tmp_path / "out")
    assert ds.manifest["splits"] == {"test": 4, "train": 4}
    s = ds.samples.to_pydict()
    assert s["sample_id"][:2] == ["fingerspelling5/A/a/color_0_0001", "fingerspelling5/A/a/color_0_0002"]
    assert s["image_path"][2] == "dataset5/A/k/color_0_0001.png"
    assert s["depth_path"][2] == "dataset5/A/k/depth_0_0001.png"
    assert s["gesture"] == ["a", "a", "k", "k"] * 2 and set(s["gesture_vocab"]) == {"asl_fingerspelling_24"}
    assert s["sequence"] == ["A"] * 4 + ["E"] * 4 and s["split"] == ["train"] * 4 + ["test"] * 4
    assert s["depth_encoding"] == ["uint16_mm"] * 4 + ["unknown"] * 4
    assert (s["image_width"][4], s["image_height"][4], s["depth_width"][4]) == (50, 44, 50)
    assert json.loads(s["extra"][3]) == {"k": 0, "nnnn": 2, "label_index": 9}  # compact index skips j
    assert ds.instances.num_rows == 0
    assert validate_dataset(tmp_path / "out") == []


def test_split_selection_dataset5_root_and_test_subjects(tmp_path, monkeypatch):
    src = make_fingerspelling5(tmp_path / "raw") / "dataset5"  # src may be dataset5 itself
    run_conversion(create_converter("fingerspelling5"), src, tmp_path / "test", splits=["test"], progress=False)
    ds = read_dataset(tmp_path / "test")
    assert ds.manifest["splits"] == {"test": 4} and ds.samples.column("image_path")[0].as_py() == "E/a/color_0_0001.png"
    monkeypatch.setattr(Fingerspelling5, "TEST_SUBJECTS", ("A",))
    run_conversion(create_converter("fingerspelling5"), src, tmp_path / "loso", progress=False)
    split = read_dataset(tmp_path / "loso").samples.to_pydict()
    assert {(q, sp) for q, sp in zip(split["sequence"], split["split"])} == {("A", "test"), ("E", "train")}


def test_bad_image_named_and_skip_writes_the_rest(tmp_path):
    src = make_fingerspelling5(tmp_path / "raw", corrupt="E/k/color_0_0002.png")
    with pytest.raises(ConversionError, match=r"color_0_0002.png: record dataset5/E/k/color_0_0002.png: field image"):
        run_conversion(create_converter("fingerspelling5"), src, tmp_path / "out", progress=False)
    summary = run_conversion(create_converter("fingerspelling5"), src, tmp_path / "out", on_error="skip",
                             progress=False)
    assert (summary.written, summary.skipped) == (7, 1)
    rows = list(csv.DictReader((tmp_path / "out" / "errors.csv").read_text().splitlines()))
    assert [(r["record"], r["field"]) for r in rows] == [("dataset5/E/k/color_0_0002.png", "image")]
    assert validate_dataset(tmp_path / "out") == []
