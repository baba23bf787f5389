"""EgoHands converter on a tiny metadata.mat in the published struct layout (written with savemat)."""

import csv
import json

import cv2
import numpy as np
import pytest
import scipy.io

from data_tools.convert import ConversionError, create_converter, run_conversion
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset

W, H = 128, 72  # fixture images; the release has 1280x720
EMPTY = np.zeros((0, 0))
# 1-based [x y] polygons and their expected 0-based boxes (official rule, clamped to the 128x72 image)
INSIDE = np.array([[10.2, 20.5], [30.7, 20.5], [30.7, 40.4], [10.2, 40.4]])  # round: 10, 21 (half up), 31, 40
INSIDE_BOX = [8.5, 19.5, 30.5, 39.5]
TOP_LEFT = np.array([[-3.0, 0.4], [5.0, 0.4], [5.0, 6.0]])  # clamped to x0 = y0 = 1
TOP_LEFT_BOX = [-0.5, -0.5, 4.5, 5.5]
BOTTOM_RIGHT = np.array([[120.0, 60.0], [135.0, 60.0], [135.0, 80.0]])  # clamped to x1 = 128, y1 = 72
BOTTOM_RIGHT_BOX = [118.5, 58.5, 127.5, 71.5]
SMALL = np.array([[50.0, 30.0], [60.0, 30.0], [55.0, 35.0]])
SMALL_BOX = [48.5, 28.5, 59.5, 34.5]

# video_id -> [(frame_num, myleft, myright, yourleft, yourright)]
VIDEOS = {
    "CARDS_COURTYARD_B_T": [(206, INSIDE, EMPTY, TOP_LEFT, BOTTOM_RIGHT), (1000, EMPTY, SMALL, EMPTY, EMPTY)],
    "CHESS_COURTYARD_H_S": [(36, SMALL, INSIDE, BOTTOM_RIGHT, TOP_LEFT)],
    "CARDS_COURTYARD_S_H": [(11, EMPTY, EMPTY, EMPTY, EMPTY)],
}
FRAME_FIELDS = ("frame_num", "myleft", "myright", "yourleft", "yourright")
VIDEO_FIELDS = ("video_id", "partner_video_id", "ego_viewer_id", "partner_id", "location_id", "activity_id",
                "labelled_frames")


def make_egohands(root, nan_at=None):
    """metadata.mat (1x3 struct ``video``, each with a 1xF struct ``labelled_frames``) + 128x72 JPEGs."""
    videos = np.zeros((1, len(VIDEOS)), dtype=[(f, "O") for f in VIDEO_FIELDS])
    for i, (vid, frames) in enumerate(VIDEOS.items()):
        lf = np.zeros((1, len(frames)), dtype=[(f, "O") for f in FRAME_FIELDS])
        for k, (num, *hands) in enumerate(frames):
            lf[0, k]["frame_num"] = np.array([[float(num)]])
            for f, poly in zip(FRAME_FIELDS[1:], hands):
                lf[0, k][f] = poly.copy()
        if nan_at == vid:
            lf[0, 0]["myleft"][1, 0] = np.nan
        activity, location, viewer, partner = vid.split("_")
        videos[0, i]["video_id"] = vid
        videos[0, i]["partner_video_id"] = f"{activity}_{location}_{partner}_{viewer}"
        videos[0, i]["ego_viewer_id"] = viewer
        videos[0, i]["partner_id"] = partner
        videos[0, i]["location_id"] = location
        videos[0, i]["activity_id"] = activity
        videos[0, i]["labelled_frames"] = lf
        (root / "_LABELLED_SAMPLES" / vid).mkdir(parents=True)
        for num, *_ in frames:
            cv2.imwrite(str(root / "_LABELLED_SAMPLES" / vid / f"frame_{num:04d}.jpg"), np.full((H, W, 3), 90, np.uint8))
    scipy.io.savemat(root / "metadata.mat", {"video": videos})
    return root


def test_fixture_has_the_published_layout(tmp_path):
    video = scipy.io.loadmat(make_egohands(tmp_path) / "metadata.mat")["video"][0]
    assert video.dtype.names == VIDEO_FIELDS and video.shape == (3,)
    lf = video[0]["labelled_frames"]
    assert lf.shape == (1, 2) and lf.dtype.names == FRAME_FIELDS
    assert lf[0, 0]["myleft"].shape == (4, 2) and lf[0, 0]["myright"].size == 0


def test_converts_exact_values_and_validates(tmp_path):
    src = make_egohands(tmp_path / "egohands")
    summary = run_conversion(create_converter("egohands"), src, tmp_path / "out", progress=False)
    assert (summary.written, summary.skipped) == (4, 0)
    ds = read_dataset(tmp_path / "out")
    samples = ds.samples.to_pylist()
    assert [s["sample_id"] for s in samples] == [
        "egohands/CARDS_COURTYARD_B_T/0206", "egohands/CARDS_COURTYARD_B_T/1000",
        "egohands/CHESS_COURTYARD_H_S/0036", "egohands/CARDS_COURTYARD_S_H/0011"]
    assert [s["split"] for s in samples] == ["test", "test", "val", "train"]
    assert ds.manifest["splits"] == {"test": 2, "train": 1, "val": 1}
    assert samples[0]["image_path"] == "_LABELLED_SAMPLES/CARDS_COURTYARD_B_T/frame_0206.jpg"
    assert (samples[0]["image_width"], samples[0]["image_height"], samples[0]["frame_index"]) == (W, H, 206)
    assert samples[0]["sequence"] == "CARDS_COURTYARD_B_T"
    assert json.loads(samples[2]["extra"]) == {"partner_video_id": "CHESS_COURTYARD_S_H", "ego_viewer_id": "H",
                                               "partner_id": "S", "location_id": "COURTYARD", "activity_id": "CHESS"}
    inst = ds.instances.to_pylist()
    assert [(i["sample_id"][-4:], i["instance_id"], i["hand_side"], i["owner"]) for i in inst] == [
        ("0206", 0, "left", "self"), ("0206", 1, "left", "other"), ("0206", 2, "right", "other"),
        ("1000", 0, "right", "self"),
        ("0036", 0, "left", "self"), ("0036", 1, "right", "self"), ("0036", 2, "left", "other"),
        ("0036", 3, "right", "other")]  # frame 0011 has no hands but is still a sample
    assert {i["side_source"] for i in inst} == {"annotation"} and {i["bbox_source"] for i in inst} == {"polygon_extent"}
    boxes = ds.array("instances", "bbox_xyxy")
    expected = [INSIDE_BOX, TOP_LEFT_BOX, BOTTOM_RIGHT_BOX, SMALL_BOX, SMALL_BOX, INSIDE_BOX, BOTTOM_RIGHT_BOX,
                TOP_LEFT_BOX]
    assert np.allclose(boxes, expected, atol=1e-6)
    assert np.allclose(np.array(inst[0]["polygon"]).reshape(-1, 2), INSIDE - 1, atol=1e-5)  # 0-based, unclipped
    assert np.allclose(np.array(inst[2]["polygon"]).reshape(-1, 2), BOTTOM_RIGHT - 1, atol=1e-5)
    assert all(i["kp2d"] is None and i["kp3d"] is None for i in inst)
    assert ds.manifest["main_split_check"] == "not checked (3 videos, need 48)"
    assert len(ds.manifest["source_files_sha256"]) == 1
    assert validate_dataset(tmp_path / "out") == []


def test_split_selection(tmp_path):
    src = make_egohands(tmp_path / "raw")
    run_conversion(create_converter("egohands"), src, tmp_path / "out", splits=["test"], progress=False)
    assert read_dataset(tmp_path / "out").manifest["splits"] == {"test": 2}


def test_bad_polygon_named_and_skip_writes_the_rest(tmp_path):
    src = make_egohands(tmp_path / "raw", nan_at="CARDS_COURTYARD_B_T")
    with pytest.raises(ConversionError, match=r"metadata.mat: record CARDS_COURTYARD_B_T/frame_0206: field myleft"):
        run_conversion(create_converter("egohands"), src, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    summary = run_conversion(create_converter("egohands"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (3, 1)
    assert read_dataset(tmp_path / "out").manifest["skipped"] == 1
    rows = list(csv.DictReader((tmp_path / "out" / "errors.csv").read_text().splitlines()))
    assert [(r["record"], r["field"]) for r in rows] == [("CARDS_COURTYARD_B_T/frame_0206", "myleft")]
    assert rows[0]["file"].endswith("metadata.mat")
    assert validate_dataset(tmp_path / "out") == []


def test_random_frame_split_option(tmp_path):
    src = make_egohands(tmp_path / "raw")
    conv = create_converter("egohands", split_rule="random", test_fraction=0.5, val_fraction=0.25, seed=3)
    run_conversion(conv, src, tmp_path / "out", progress=False)
    ds = read_dataset(tmp_path / "out")
    samples = ds.samples.to_pandas()
    expected = [conv.split_of(vid, k) for vid, frames in VIDEOS.items() for k in range(len(frames))]
    assert sorted(samples["split"]) == sorted(expected)
    # the hash is per (seed, video, k): another seed moves at least one of the frames over many seeds
    assert len({tuple(create_converter("egohands", split_rule="random", test_fraction=0.5, seed=s).split_of(v, 0)
                      for v in VIDEOS) for s in range(8)}) > 1
    assert ds.manifest["split_rule"].startswith("random per frame")
    assert validate_dataset(tmp_path / "out") == []
    with pytest.raises(ValueError, match="split_rule"):
        create_converter("egohands", split_rule="by_location")


def test_cli_passes_converter_options(tmp_path):
    from data_tools.cli import main

    src = make_egohands(tmp_path / "raw")
    rc = main(["convert", "egohands", "--src", str(src), "--out", str(tmp_path / "out"),
               "--option", "split_rule=random", "--option", "test_fraction=0.99"])
    assert rc == 0
    ds = read_dataset(tmp_path / "out")
    assert set(ds.samples.column("split").to_pylist()) <= {"test", "train"}
    assert "test 0.99" in ds.manifest["split_rule"]


@pytest.mark.parametrize("video_id", ["../../escaped", "/abs/escaped", "..", ""])
def test_video_id_that_is_a_path_is_refused(tmp_path, video_id):
    """Image paths are built from metadata.mat's video_id: one that is not a plain folder name (it would
    reach an image outside _LABELLED_SAMPLES, here one that exists) is a named error, skippable."""
    src = make_egohands(tmp_path / "egohands")
    meta = scipy.io.loadmat(src / "metadata.mat")
    meta["video"][0, 1]["video_id"] = np.array([video_id])  # CHESS_COURTYARD_H_S, frame 36
    scipy.io.savemat(src / "metadata.mat", {"video": meta["video"]})
    escaped = src / "_LABELLED_SAMPLES" / video_id / "frame_0036.jpg"
    if video_id.startswith("../"):
        escaped.parent.mkdir(parents=True)
        cv2.imwrite(str(escaped), np.full((H, W, 3), 90, np.uint8))
    with pytest.raises(ConversionError, match=r"metadata.mat: record .*: field video_id: .* is not a plain folder name"):
        run_conversion(create_converter("egohands"), src, tmp_path / "out", progress=False)
    summary = run_conversion(create_converter("egohands"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (3, 1)
    ds = read_dataset(tmp_path / "out")
    assert not any(".." in p or p.startswith("/") for p in ds.samples.column("image_path").to_pylist())
    rows = list(csv.DictReader((tmp_path / "out" / "errors.csv").read_text().splitlines()))
    assert [r["field"] for r in rows] == ["video_id"] and rows[0]["file"].endswith("metadata.mat")


def test_damaged_metadata_is_named(tmp_path):
    src = make_egohands(tmp_path / "raw")
    data = bytearray((src / "metadata.mat").read_bytes())
    data[128:132] = (100).to_bytes(4, "little")  # the first element's type: not miMATRIX (scipy: TypeError)
    (src / "metadata.mat").write_bytes(bytes(data))
    with pytest.raises(ConversionError, match=r"metadata.mat: record -: field video: unreadable metadata"):
        run_conversion(create_converter("egohands"), src, tmp_path / "out", progress=False)
