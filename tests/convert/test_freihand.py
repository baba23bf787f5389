"""FreiHAND converter on a tiny fixture in the published layout (data_tools.fixtures.freihand); also
the runner's resume, idempotence and --on-error behaviour."""

import csv
import json

import numpy as np
import pytest

from data_tools.cli import main as data_main
from data_tools.convert import ConversionError, create_converter, run_conversion
from data_tools.convert.base import Converter
from data_tools.fixtures.freihand import K, make_freihand, xyz
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset


def test_converts_exact_values_and_validates(tmp_path):
    src = make_freihand(tmp_path / "FreiHAND_pub_v2")
    summary = run_conversion(create_converter("freihand"), src, tmp_path / "out", progress=False)
    assert (summary.written, summary.skipped) == (4, 0)
    ds = read_dataset(tmp_path / "out")
    ids = ds.samples.column("sample_id").to_pylist()
    assert ids == ["freihand/training/00000000", "freihand/training/00000001", "freihand/training/00000002",
                   "freihand/training/00000004"]
    kp3d = ds.array("instances", "kp3d")
    assert np.allclose(kp3d[1], np.array(xyz(1)) * 1000, atol=1e-3)  # metres -> mm, identity joint order
    assert np.allclose(kp3d[3], kp3d[1])  # the "hom" version shares sample 1's annotation
    uvw = kp3d[1] @ np.array(K[1]).T
    assert np.allclose(ds.array("instances", "kp2d")[1], uvw[:, :2] / uvw[:, 2:], atol=1e-3)
    assert set(ds.instances.column("hand_side").to_pylist()) == {"right"}
    assert (ds.array("instances", "kp3d_state") == 3).all()
    assert np.allclose(ds.array("instances", "mano")[2], np.arange(61) * 0.01 + 2, atol=1e-6)
    assert json.loads(ds.samples.column("extra")[3].as_py())["sample_version"] == "hom"
    assert ds.samples.column("mask_path")[3].as_py() == "training/mask/00000001.jpg"
    assert ds.manifest["converter"] == "freihand" and len(ds.manifest["source_files_sha256"]) == 4
    assert ds.manifest["image_root"] == str(src.resolve())
    assert validate_dataset(tmp_path / "out") == []


def test_bad_record_named_and_skip_writes_the_rest(tmp_path):
    src = make_freihand(tmp_path / "raw", bad_joint_count_at=2)
    with pytest.raises(ConversionError, match=r"training_xyz.json: record 00000002 \(gs\): field xyz"):
        run_conversion(create_converter("freihand"), src, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    assert data_main(["convert", "freihand", "--src", str(src), "--out", str(tmp_path / "out"), "--on-error", "skip"]) == 0
    ds = read_dataset(tmp_path / "out")
    assert ds.samples.num_rows == 3 and ds.manifest["skipped"] == 1
    with open(tmp_path / "out" / "errors.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["record"], r["field"]) for r in rows] == [("00000002 (gs)", "xyz")]
    assert rows[0]["file"].endswith("training_xyz.json")


def test_ragged_intrinsics_are_a_named_error(tmp_path):
    src = make_freihand(tmp_path / "raw")
    K_bad = json.loads((src / "training_K.json").read_text())
    K_bad[1][2] = [0, 1]  # a ragged 3x3
    (src / "training_K.json").write_text(json.dumps(K_bad))
    with pytest.raises(ConversionError, match=r"training_K.json: record 00000001 \(gs\): field K: entry \[2\] has 2 "):
        run_conversion(create_converter("freihand"), src, tmp_path / "out", progress=False)


def _set_entry(src, name, index, value):
    """Replace entry ``index`` of the published JSON list ``src/name``."""
    values = json.loads((src / name).read_text())
    values[index] = value
    (src / name).write_text(json.dumps(values))


@pytest.mark.parametrize("scale", [[0.03], [0.03, 0.04], "0.03", None, {"scale": 0.03}])
def test_scale_of_the_wrong_shape_is_named_and_skipped_per_image_version(tmp_path, scale):
    """training_scale.json holds one number per sample; a list (or anything else) there is a named
    error, and with skip each image version of the sample is its own errors.csv row."""
    src = make_freihand(tmp_path / "raw")
    _set_entry(src, "training_scale.json", 1, scale)  # sample 1 has the gs and hom images
    with pytest.raises(ConversionError, match=r"training_scale.json: record 00000001 \(gs\): field scale: the value is"):
        run_conversion(create_converter("freihand"), src, tmp_path / "out", progress=False)
    summary = run_conversion(create_converter("freihand"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (2, 2)
    with open(tmp_path / "out" / "errors.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["record"], r["field"]) for r in rows] == [("00000001 (gs)", "scale"), ("00000001 (hom)", "scale")]
    assert all(r["file"].endswith("training_scale.json") for r in rows)


@pytest.mark.parametrize("name, field, value, message", [
    ("training_K.json", "K", {"fx": 500}, r"the value is an object, expected a list of 3"),
    ("training_K.json", "K", [["500", 0, 111.5], [0, 500, 111.5], [0, 0, 1]], r"entry \[0\]\[0\] is a string"),
    ("training_K.json", "K", [[500, 0, 111.5], [0, 500, True], [0, 0, 1]], r"entry \[1\]\[2\] is a boolean"),
    ("training_xyz.json", "xyz", [[0.0, 0.0, [0.5]]] * 21, r"entry \[0\]\[2\] is a list of 1, expected a number"),
    ("training_xyz.json", "xyz", [[0.0, 0.0, 0.5, 1.0]] * 21, r"entry \[0\] has 4 entries, expected 3"),
    ("training_xyz.json", "xyz", None, r"the value is null"),
    ("training_xyz.json", "xyz", [[0.0, 0.0, 10 ** 400]] * 21, r"number out of range"),
    ("training_mano.json", "mano", [[0.0] * 60], r"entry \[0\] has 60 entries, expected 61"),
    ("training_mano.json", "mano", [[[0.0]] * 61], r"entry \[0\]\[0\] is a list of 1, expected a number"),
])
def test_wrong_shaped_json_values_are_named(tmp_path, name, field, value, message):
    src = make_freihand(tmp_path / "raw")
    _set_entry(src, name, 2, value)
    with pytest.raises(ConversionError, match=rf"{name}: record 00000002 \(gs\): field {field}: {message}"):
        run_conversion(create_converter("freihand"), src, tmp_path / "out", progress=False)
    summary = run_conversion(create_converter("freihand"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (3, 1)


def test_flat_mano_entry_is_accepted(tmp_path):
    src = make_freihand(tmp_path / "raw")
    _set_entry(src, "training_mano.json", 2, list(np.arange(61) * 0.01 + 2))
    run_conversion(create_converter("freihand"), src, tmp_path / "out", progress=False)
    assert np.allclose(read_dataset(tmp_path / "out").array("instances", "mano")[2], np.arange(61) * 0.01 + 2)


@pytest.mark.parametrize("content, message", [
    (b"[0.03, 0.03, \xff\xfe0.03]", r"field json: not UTF-8 text \(invalid byte at offset 13\)"),
    (b"\xef\xbb\xbf[0.03, 0.03, 0.03]", r"field json: invalid JSON"),  # a BOM is not JSON
    (b"[0.03, 0.03, ", r"field json: invalid JSON"),
    (b"[" * 100000, r"field json: invalid JSON"),
    (b'{"0": 0.03}', r"field scale: top level is an object, expected a list"),
    (b"0.03", r"field scale: top level is a number, expected a list"),
])
def test_unreadable_json_file_is_named(tmp_path, content, message):
    src = make_freihand(tmp_path / "raw")
    (src / "training_scale.json").write_bytes(content)
    with pytest.raises(ConversionError, match=rf"training_scale.json: record -: {message}"):
        run_conversion(create_converter("freihand"), src, tmp_path / "out", progress=False)
    assert data_main(["convert", "freihand", "--src", str(src), "--out", str(tmp_path / "out"),
                      "--on-error", "skip"]) != 0
    assert not (tmp_path / "out").exists()


def test_killed_conversion_resumes_to_the_clean_result(tmp_path, monkeypatch):
    src = make_freihand(tmp_path / "raw")
    clean = run_conversion(create_converter("freihand"), src, tmp_path / "clean", shard_size=1, progress=False)
    calls = {"n": 0}
    original = type(create_converter("freihand")).convert

    def dying(self, src_, item):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt  # killed mid-way, after two shards
        return original(self, src_, item)

    monkeypatch.setattr(type(create_converter("freihand")), "convert", dying)
    with pytest.raises(KeyboardInterrupt):
        run_conversion(create_converter("freihand"), src, tmp_path / "out", shard_size=1, progress=False)
    assert not (tmp_path / "out").exists() and (tmp_path / ".out.partial" / "shards" / "00001").is_dir()
    monkeypatch.setattr(type(create_converter("freihand")), "convert", original)
    calls["n"] = 0
    resumed = run_conversion(create_converter("freihand"), src, tmp_path / "out", shard_size=1, progress=False)
    assert resumed.written == clean.written
    a, b = read_dataset(tmp_path / "clean"), read_dataset(tmp_path / "out")
    assert a.samples.equals(b.samples) and a.instances.equals(b.instances)
    assert not (tmp_path / ".out.partial").exists()
    # idempotent: a second run finds the output up to date
    again = run_conversion(create_converter("freihand"), src, tmp_path / "out", shard_size=1, progress=False)
    assert again.up_to_date and again.written == clean.written


def test_registry_names_every_converter():
    from data_tools.convert import CONVERTERS

    for name, cls in CONVERTERS.items():
        assert issubclass(cls, Converter) and cls.name == name and cls.splits and cls.dataset


def test_state_covers_options_on_error_and_the_items(tmp_path):
    """A finished output is reused only for the same items, options and error policy."""
    src = make_freihand(tmp_path / "raw", bad_joint_count_at=2)
    out = tmp_path / "out"
    skipped = run_conversion(create_converter("freihand"), src, out, on_error="skip", progress=False)
    again = run_conversion(create_converter("freihand"), src, out, on_error="skip", progress=False)
    assert again.up_to_date and again.skipped == skipped.skipped == 1
    with pytest.raises(ConversionError):  # a stricter policy is a new conversion, not "up to date"
        run_conversion(create_converter("freihand"), src, out, on_error="fail", progress=False)
    (src / "training" / "rgb" / "00000004.jpg").unlink()  # same annotations, different image set
    fewer = run_conversion(create_converter("freihand"), src, out, on_error="skip", progress=False)
    assert not fewer.up_to_date and fewer.written == 2
