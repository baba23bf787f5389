import numpy as np
import pytest

from handkit.data import schema as S


def _samples():
    return S.table_from_records(
        "samples",
        [
            {"sample_id": "a", "dataset": "t", "split": "train", "image_path": "a.png", "image_width": 8, "image_height": 6, "K": np.eye(3)},
            {"sample_id": "b", "dataset": "t", "split": "val", "image_path": "b.png", "image_width": 8, "image_height": 6},
        ],
    )


def _instances():
    kp3d = np.arange(63, dtype=np.float32).reshape(21, 3)
    return S.table_from_records(
        "instances",
        [
            {"sample_id": "a", "instance_id": 0, "hand_side": "left", "side_source": "synthetic", "bbox_xyxy": [1, 2, 3, 4],
                 "bbox_source": "synthetic", "kp3d": kp3d, "kp3d_state": np.full(21, 3), "polygon": np.zeros((5, 2))},
        ],
    )


def test_roundtrip_preserves_values_shapes_and_nulls(tmp_path):
    out = tmp_path / "ds"
    samples = _samples()
    with S.atomic_dataset_dir(out) as tmp:
        S.write_tables(tmp, S.make_manifest("t", samples), samples, _instances())
    ds = S.read_dataset(out)
    assert ds.manifest["splits"] == {"train": 1, "val": 1}
    K = ds.array("samples", "K")
    assert K.shape == (2, 3, 3) and np.array_equal(K[0], np.eye(3)) and np.isnan(K[1]).all()
    kp3d = ds.array("instances", "kp3d")
    assert kp3d.shape == (1, 21, 3) and kp3d[0, 20, 2] == 62
    assert ds.array("instances", "kp3d_state").dtype == np.uint8
    assert np.isnan(ds.array("instances", "kp2d")).all()
    assert ds.instances.schema.equals(S.arrow_schema("instances"), check_metadata=False)
    assert ds.bodies is None


def test_wrong_shape_and_unknown_column_are_named():
    with pytest.raises(ValueError, match="kp3d"):
        S.table_from_records("instances", [{"sample_id": "a", "instance_id": 0, "hand_side": "left", "side_source": "none",
                                                 "bbox_xyxy": [0, 0, 1, 1], "bbox_source": "annotation", "kp3d": np.zeros(5)}])
    with pytest.raises(ValueError, match="bogus"):
        S.table_from_records("samples", [{"sample_id": "a", "bogus": 1}])


def test_atomic_dir_leaves_nothing_on_failure_and_keeps_old_data(tmp_path):
    out = tmp_path / "ds"
    samples = _samples()
    with S.atomic_dataset_dir(out) as tmp:
        S.write_tables(tmp, S.make_manifest("t", samples), samples, _instances())
    with pytest.raises(RuntimeError), S.atomic_dataset_dir(out) as tmp:
        (tmp / "partial.txt").write_text("half")
        raise RuntimeError("crash mid-way")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
    assert not (out / "partial.txt").exists()
    assert S.read_dataset(out).manifest["dataset"] == "t"


def test_read_names_missing_parts(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        S.read_dataset(tmp_path)
    (tmp_path / "manifest.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match="samples"):
        S.read_dataset(tmp_path)


def test_table_from_columns_matches_records_and_checks_shapes():
    kp3d = np.arange(2 * 63, dtype=np.float32).reshape(2, 21, 3)
    cols = {"sample_id": ["a", "b"], "instance_id": np.array([0, 1], np.int16), "hand_side": ["left", "right"],
            "side_source": ["synthetic"] * 2, "bbox_xyxy": np.zeros((2, 4)), "bbox_source": ["synthetic"] * 2, "kp3d": kp3d}
    t = S.table_from_columns("instances", 2, cols)
    recs = [{k: v[i] for k, v in cols.items()} for i in range(2)]
    assert t.equals(S.table_from_records("instances", recs))
    with pytest.raises(ValueError, match="kp3d"):
        S.table_from_columns("instances", 2, {**cols, "kp3d": np.zeros((2, 5))})
