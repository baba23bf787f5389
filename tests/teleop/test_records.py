"""The per-hand record stream: JSON Lines round trip, validation, and dataset sequences."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handkit.data.schema import (
    atomic_dataset_dir,
    make_manifest,
    read_dataset,
    table_from_records,
    write_tables,
)
from handkit.data.synth.gestures import GESTURES
from handkit.data.synth.hand_model import forward_kinematics
from handkit.geometry import palm_frame, quat_to_rotmat
from handkit.pipeline.records import (
    RECORD_SCHEMA_VERSION,
    HandRecord,
    read_records,
    record_from_joints,
    records_from_dataset,
    write_records,
)


def joints_at(wrist, side="right", gesture="5"):
    return forward_kinematics(GESTURES[gesture], side=side)[0] + np.asarray(wrist, float)


def stream():
    a = record_from_joints(0, 0.0, "right", joints_at([10, 20, 500]), score=0.9, gesture="5")
    b = record_from_joints(0, 0.0, "left", joints_at([-10, 20, 500], "left"), score=0.8)
    nan = HandRecord(
        2, 2 / 30, "right", float("nan"), np.full((21, 3), np.nan), np.full(3, np.nan), np.full(4, np.nan)
    )
    return [[a, b], [], [nan]]


def test_record_from_joints_is_root_relative_with_the_palm_quaternion():
    j = joints_at([10, 20, 500], gesture="C")
    rec = record_from_joints(3, 0.1, "right", j)
    np.testing.assert_array_equal(rec.wrist, [10, 20, 500])
    np.testing.assert_array_equal(rec.joints[0], 0.0)
    np.testing.assert_allclose(rec.joints_abs, j)
    np.testing.assert_allclose(quat_to_rotmat(rec.quat), palm_frame(j, "right"), atol=1e-12)
    assert rec.is_finite and rec.gesture is None
    with pytest.raises(ValueError, match="HandRecord.side"):
        HandRecord(0, 0.0, "unknown", 1.0, rec.joints, rec.wrist, rec.quat)
    with pytest.raises(ValueError, match="HandRecord.joints"):
        HandRecord(0, 0.0, "right", 1.0, np.zeros((20, 3)), np.zeros(3), np.r_[1.0, 0, 0, 0])


def test_write_read_round_trip(tmp_path):
    path = write_records(tmp_path / "s.jsonl", stream(), source="test")
    lines = path.read_text().splitlines()
    header = json.loads(lines[0])
    assert header == {"schema": "handkit.hand_records", "version": RECORD_SCHEMA_VERSION, "source": "test"}
    assert len(lines) == 4 and json.loads(lines[3])["wrist"] == [None, None, None]
    head, frames = read_records(path)
    assert head["source"] == "test" and [len(f) for f in frames] == [2, 0, 1]
    for got, want in zip(frames[0], stream()[0]):
        np.testing.assert_array_equal(got.joints, want.joints)
        np.testing.assert_array_equal(got.quat, want.quat)
        assert (got.side, got.score, got.gesture, got.t) == (want.side, want.score, want.gesture, want.t)
    assert not frames[2][0].is_finite and np.isnan(frames[2][0].score)
    assert [p.name for p in tmp_path.iterdir()] == ["s.jsonl"]  # no temp file left


def test_failed_write_keeps_the_old_file(tmp_path):
    path = write_records(tmp_path / "s.jsonl", stream())
    before = path.read_text()
    with pytest.raises(AttributeError):
        write_records(path, [[stream()[0][0], "not a record"]])
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["s.jsonl"]


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda o: o.pop("score"), r":3: missing field 'score'"),
        (lambda o: o.update(side="middle"), r":3: field 'side'"),
        (lambda o: o.update(joints=o["joints"][:20]), r":3: field 'joints': expected shape \(21, 3\)"),
        (lambda o: o.update(quat=[1, 0, 0, "x"]), r":3: field 'quat': values must be numbers"),
        (lambda o: o.update(frame=-1), r":3: field 'frame'"),
        (lambda o: o.update(extra=1), r":3: unknown field 'extra'"),
    ],
)
def test_validation_names_line_and_field(tmp_path, edit, match):
    path = write_records(tmp_path / "s.jsonl", stream())
    lines = path.read_text().splitlines()
    obj = json.loads(lines[2])
    edit(obj)
    lines[2] = json.dumps(obj)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=match):
        read_records(path)


def test_bad_header_and_json(tmp_path):
    path = tmp_path / "s.jsonl"
    path.write_text('{"schema": "handkit.hand_records", "version": "0.9"}\n')
    with pytest.raises(ValueError, match=r":1: field 'version'"):
        read_records(path)
    path.write_text('{"frame": 0}\n')
    with pytest.raises(ValueError, match=r":1: first line must be a header"):
        read_records(path)
    path.write_text('{"schema": "handkit.hand_records", "version": "1.0"}\n{oops\n')
    with pytest.raises(ValueError, match=r":2: invalid JSON"):
        read_records(path)


def test_records_from_dataset(tmp_path):
    samples, instances = [], []
    for sid, frame in (("s2", 2), ("s0", 0), ("s1", 1)):
        samples.append(
            {
                "sample_id": sid,
                "dataset": "toy",
                "split": "test",
                "sequence": "a",
                "frame_index": frame,
                "image_path": f"{sid}.png",
                "image_width": 64,
                "image_height": 64,
                "gesture": "C",
            }
        )
        instances.append(
            {
                "sample_id": sid,
                "instance_id": 0,
                "hand_side": "right",
                "side_source": "annotation",
                "bbox_xyxy": [0, 0, 1, 1],
                "bbox_source": "annotation",
                "kp3d": joints_at([frame * 10.0, 0, 500]),
                "kp3d_state": np.full(21, 2, np.uint8),
                "kp3d_frame": "color_camera",
            }
        )
    instances.append(  # a hand without 3D joints is skipped
        {
            "sample_id": "s1",
            "instance_id": 1,
            "hand_side": "left",
            "side_source": "annotation",
            "bbox_xyxy": [0, 0, 1, 1],
            "bbox_source": "annotation",
        }
    )
    st, it = table_from_records("samples", samples), table_from_records("instances", instances)
    with atomic_dataset_dir(tmp_path / "toy") as d:
        write_tables(d, make_manifest("toy", st), st, it)
    frames = records_from_dataset(read_dataset(tmp_path / "toy"), fps=10.0)
    assert [len(f) for f in frames] == [1, 1, 1]
    assert [f[0].t for f in frames] == [0.0, 0.1, 0.2]
    np.testing.assert_allclose([f[0].wrist[0] for f in frames], [0.0, 10.0, 20.0])
    assert frames[1][0].gesture == "C" and frames[1][0].side == "right"
    np.testing.assert_allclose(frames[0][0].joints, joints_at([0, 0, 0]), atol=1e-4)  # stored as float32
