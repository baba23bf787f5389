"""COCO export -> import round trip loses nothing a COCO file carries (boxes, 2D keypoints with
visibility, side), nor the handkit fields it carries in attributes."""

import json

import numpy as np
import pytest

from data_tools.cli import main as data_main
from data_tools.coco import export_coco, import_coco
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from handkit.data.synth import generate_dataset

    return generate_dataset(tmp_path_factory.mktemp("coco") / "scenes", n=6, seed=2, kind="scenes", image_size=64, progress=False)


@pytest.mark.parametrize("side_as", ["category", "attribute"])
def test_round_trip_is_lossless(scenes, tmp_path, side_as):
    js = tmp_path / "hands.json"
    assert data_main(["export-coco", str(scenes), "--out", str(js), "--side-as", side_as]) == 0
    coco = json.loads(js.read_text())
    ann = coco["annotations"][0]
    assert len(ann["keypoints"]) == 63 and ann["bbox"][2] > 0
    assert {c["name"] for c in coco["categories"]} == ({"left", "right", "unknown"} if side_as == "category" else {"hand"})
    if side_as == "category":
        names = {c["id"]: c["name"] for c in coco["categories"]}
        assert all(names[a["category_id"]] == a["attributes"]["side"] for a in coco["annotations"])
    assert data_main(["import-coco", str(js), "--out", str(tmp_path / "back")]) == 0
    a, b = read_dataset(scenes), read_dataset(tmp_path / "back")
    for col in ("sample_id", "split", "image_path", "image_width", "K", "gesture"):
        assert a.samples.column(col).equals(b.samples.column(col)), col
    for col in ("sample_id", "instance_id", "hand_side", "side_source", "bbox_xyxy", "kp2d", "kp2d_state", "kp3d",
                "kp3d_state", "gesture"):
        assert a.instances.column(col).equals(b.instances.column(col)), col
    assert validate_dataset(tmp_path / "back") == []


def test_coco_visibility_mapping_and_plain_tool_files(tmp_path):
    """A labelling tool's file without handkit attributes still imports: visibility -> states, side from category."""
    coco = {
        "images": [{"id": 7, "file_name": "a.png", "width": 40, "height": 30}],
        "categories": [{"id": 1, "name": "left"}, {"id": 2, "name": "right"}],
        "annotations": [{"id": 1, "image_id": 7, "category_id": 2, "bbox": [1, 2, 10, 12],
                         "keypoints": [5.0, 6.0, 2] * 20 + [0, 0, 0]}],
    }
    js = tmp_path / "tool.json"
    js.write_text(json.dumps(coco))
    import_coco(js, tmp_path / "ds", image_root=str(tmp_path))
    ds = read_dataset(tmp_path / "ds")
    assert ds.instances.column("hand_side").to_pylist() == ["right"]
    assert np.array_equal(ds.array("instances", "kp2d_state")[0], [2] * 20 + [0])
    assert np.allclose(ds.array("instances", "bbox_xyxy")[0], [1, 2, 11, 14])
    bad = dict(coco, annotations=[dict(coco["annotations"][0], keypoints=[1.0, 2.0, 2] * 5)])
    js.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"annotations\[0\].*keypoints"):
        import_coco(js, tmp_path / "ds2")
    assert export_coco(tmp_path / "ds", tmp_path / "again.json") == {"images": 1, "annotations": 1}
