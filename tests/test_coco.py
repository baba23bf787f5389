"""COCO export -> import round trip loses nothing a COCO file carries (boxes, 2D keypoints with
visibility, side), nor the handkit fields it carries in attributes."""

import json

import cv2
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


def write_images(root, names=("a.png", "sub/b.jpg", "c.png"), width=40, height=30):
    """Tiny real images (PNG / JPEG by extension) at ``root / name``; returns ``root``."""
    for name in names:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        assert cv2.imwrite(str(root / name), np.full((height, width, 3), 100, np.uint8))
    return root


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
    write_images(tmp_path / "images")
    import_coco(js, tmp_path / "ds", image_root=str(tmp_path / "images"))  # the output may not lie in the images
    ds = read_dataset(tmp_path / "ds")
    assert ds.instances.column("hand_side").to_pylist() == ["right"]
    assert np.array_equal(ds.array("instances", "kp2d_state")[0], [2] * 20 + [0])
    assert np.allclose(ds.array("instances", "bbox_xyxy")[0], [1, 2, 11, 14])
    bad = dict(coco, annotations=[dict(coco["annotations"][0], keypoints=[1.0, 2.0, 2] * 5)])
    js.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"annotations\[0\].*keypoints"):
        import_coco(js, tmp_path / "ds2")
    assert export_coco(tmp_path / "ds", tmp_path / "again.json") == {"images": 1, "annotations": 1}


TOOL_FILE = {
    "images": [{"id": 7, "file_name": "a.png", "width": 40, "height": 30},
               {"id": 8, "file_name": "sub/b.jpg", "width": 40, "height": 30}],
    "categories": [{"id": 1, "name": "left"}, {"id": 2, "name": "right"}],
    "annotations": [{"id": 1, "image_id": 7, "category_id": 2, "bbox": [1, 2, 10, 12],
                     "keypoints": [5.0, 6.0, 2] * 21},
                    {"id": 2, "image_id": 8, "category_id": 1, "bbox": [3, 4, 5, 6],
                     "keypoints": [7.0, 8.0, 1] * 21}],
}


def _edit(entries, index, **fields):
    """A copy of ``TOOL_FILE`` with ``fields`` set (None: removed) in ``entries[index]``."""
    coco = json.loads(json.dumps(TOOL_FILE))
    entry = coco[entries][index]
    for k, v in fields.items():
        if v is None:
            entry.pop(k)
        else:
            entry[k] = v
    return coco


def _import(tmp_path, coco):
    js = tmp_path / "tool.json"
    js.write_text(json.dumps(coco))
    return import_coco(js, tmp_path / "ds", image_root=str(write_images(tmp_path / "images")))


def test_plain_tool_file_imports(tmp_path):
    assert _import(tmp_path, TOOL_FILE) == {"samples": 2, "instances": 2}
    ds = read_dataset(tmp_path / "ds")
    assert ds.instances.column("hand_side").to_pylist() == ["right", "left"]
    assert ds.samples.column("image_path").to_pylist() == ["a.png", "sub/b.jpg"]
    assert validate_dataset(tmp_path / "ds") == []  # the images are there, with the sizes the file gives


@pytest.mark.parametrize("entries, index, fields, message", [
    # an annotation of an image that is not in the file (was a KeyError)
    ("annotations", 1, {"image_id": 99}, r"annotations\[1\]: field 'image_id': 99 is not the id of any image"),
    ("annotations", 0, {"image_id": [7]}, r"annotations\[0\]: field 'image_id' is a list of 1, expected an integer id"),
    ("annotations", 0, {"image_id": None}, r"annotations\[0\]: missing field 'image_id'"),
    ("images", 1, {"id": 7}, r"images\[1\]: field 'id': image id 7 repeats images\[0\]"),
    ("annotations", 1, {"bbox": [3, 4, 5]}, r"annotations\[1\]: field 'bbox' is a list of 3, expected a list of 4 numbers"),
    ("annotations", 1, {"bbox": {"x": 3}}, r"annotations\[1\]: field 'bbox' is an object, expected a list of 4"),
    ("annotations", 1, {"bbox": ["3", 4, 5, 6]}, r"annotations\[1\]: field 'bbox': entry 0 is a string"),
    ("annotations", 1, {"bbox": [3, 4, -5, 6]}, r"annotations\[1\]: field 'bbox' .* negative width"),
    ("annotations", 0, {"keypoints": [5.0, 6.0, 2] * 20 + [5.0, 6.0]},
     r"annotations\[0\]: field 'keypoints' is a list of 62, expected a list of 63 numbers"),
    ("annotations", 0, {"keypoints": ["5.0", 6.0, 2] * 21}, r"annotations\[0\]: field 'keypoints': entry 0 is a string"),
    ("annotations", 0, {"keypoints": [[5.0, 6.0, 2]] * 21}, r"annotations\[0\]: field 'keypoints' is a list of 21, "),
    ("annotations", 0, {"keypoints": [True, 6.0, 2] * 21}, r"annotations\[0\]: field 'keypoints': entry 0 is a boolean"),
    ("annotations", 0, {"attributes": [1]}, r"annotations\[0\]: field 'attributes': is a list of 1, expected an object"),
    ("images", 0, {"width": "40"}, r"images\[0\]: field 'width' is '40', expected a positive integer"),
    ("images", 0, {"height": 0}, r"images\[0\]: field 'height' is 0, expected a positive integer"),
    # image paths must stay under the image root
    ("images", 1, {"file_name": "../../etc/passwd"},
     r"images\[1\]: field 'file_name' '../../etc/passwd' is not a path under the image root"),
    ("images", 0, {"file_name": "/etc/passwd"}, r"images\[0\]: field 'file_name' '/etc/passwd' is not a path under"),
    ("images", 0, {"file_name": "sub/../../x.png"}, r"images\[0\]: field 'file_name' 'sub/../../x.png' is not a path"),
    ("images", 0, {"file_name": ""}, r"images\[0\]: field 'file_name' is empty, expected a relative path"),
    ("images", 0, {"file_name": 3}, r"images\[0\]: field 'file_name' is a number, expected a relative path"),
    ("images", 0, {"handkit": {"mask_path": "../m.png"}}, r"images\[0\]: field 'handkit.mask_path' '../m.png' is not"),
    ("images", 0, {"handkit": {"depth_path": "/d.png"}}, r"images\[0\]: field 'handkit.depth_path' '/d.png' is not"),
])
def test_malformed_entries_are_named(tmp_path, entries, index, fields, message):
    with pytest.raises(ValueError, match=rf"tool.json: {message}"):
        _import(tmp_path, _edit(entries, index, **fields))
    assert not (tmp_path / "ds").exists()


def test_paths_inside_the_image_root_are_kept(tmp_path):
    _import(tmp_path, _edit("images", 1, file_name="sub/../c.png"))
    assert read_dataset(tmp_path / "ds").samples.column("image_path").to_pylist() == ["a.png", "sub/../c.png"]


@pytest.mark.parametrize("content, message", [
    (b'{"images": [], "categories": [], "annotations": [], "info": "\xff\xfe"}',
     r"tool.json: not UTF-8 text \(invalid byte at offset 61\)"),
    (b'{"images": [', r"tool.json: invalid JSON"),
    (b"[]", r"tool.json: is a list of 0, expected an object"),
    (b'{"images": {}, "categories": [], "annotations": []}', r"tool.json: field 'images': is an object, expected a list"),
])
def test_unreadable_file_is_named(tmp_path, content, message):
    js = tmp_path / "tool.json"
    js.write_bytes(content)
    with pytest.raises(ValueError, match=message):
        import_coco(js, tmp_path / "ds", image_root=str(tmp_path / "images"))
    # the CLI reports it as an error, without a traceback
    assert data_main(["import-coco", str(js), "--out", str(tmp_path / "ds"), "--image-root", str(tmp_path / "img")]) != 0


def test_utf8_bom_is_accepted(tmp_path):
    js = tmp_path / "tool.json"
    js.write_bytes(b"\xef\xbb\xbf" + json.dumps(TOOL_FILE).encode())
    images = write_images(tmp_path / "images")
    assert import_coco(js, tmp_path / "ds", image_root=str(images)) == {"samples": 2, "instances": 2}


def test_relative_image_root_is_taken_from_the_current_folder(tmp_path, monkeypatch):
    work = tmp_path / "work"
    write_images(work / "frames")
    (tmp_path / "tool.json").write_text(json.dumps(TOOL_FILE))
    monkeypatch.chdir(work)
    assert data_main(["import-coco", str(tmp_path / "tool.json"), "--out", "../ds", "--image-root", "frames"]) == 0
    ds = read_dataset(tmp_path / "ds")
    assert ds.manifest["image_root"] == str((work / "frames").resolve())
    assert ds.resolve("sub/b.jpg").is_file()
    assert validate_dataset(tmp_path / "ds") == []  # every image path points at a real file


@pytest.mark.parametrize("entries, index, fields, field", [
    ("images", 1, {"file_name": "sub/missing.jpg"}, "file_name"),
    ("images", 1, {"handkit": {"depth_path": "depth/b.png"}}, "handkit.depth_path"),
])
def test_missing_image_names_the_file_entry_and_path(tmp_path, capsys, entries, index, fields, field):
    js = tmp_path / "tool.json"
    js.write_text(json.dumps(_edit(entries, index, **fields)))
    images = write_images(tmp_path / "images")
    assert data_main(["import-coco", str(js), "--out", str(tmp_path / "ds"), "--image-root", str(images)]) == 2
    out = capsys.readouterr().out
    name = fields.get("file_name") or fields["handkit"]["depth_path"]
    assert f"{js}: images[1] (id 8): field '{field}' '{name}': no such file {images / name}" in out
    assert not (tmp_path / "ds").exists()


def test_image_root_must_be_given_or_recorded(tmp_path, capsys):
    js = tmp_path / "tool.json"
    js.write_text(json.dumps(TOOL_FILE))
    assert data_main(["import-coco", str(js), "--out", str(tmp_path / "ds")]) == 2
    assert "names no image root (no 'handkit_manifest.image_root'); pass --image-root" in capsys.readouterr().out
    assert data_main(["import-coco", str(js), "--out", str(tmp_path / "ds"), "--image-root", str(tmp_path / "no")]) == 2
    assert f"image root {tmp_path / 'no'} is not a folder" in capsys.readouterr().out
    assert not (tmp_path / "ds").exists()
