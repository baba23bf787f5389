"""The per-hand record stream: JSON Lines round trip, validation, and dataset sequences."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from handkit.capture.records import (
    MAX_RECORD_GAP_S,
    MAX_STREAM_DURATION_S,
    RECORD_SCHEMA_VERSION,
    HandRecord,
    read_records,
    record_from_kp3d,
    records_from_dataset,
    write_records,
)
from handkit.data.schema import (
    atomic_dataset_dir,
    make_manifest,
    read_dataset,
    table_from_records,
    write_tables,
)
from handkit.hand.gestures import GESTURES
from handkit.hand.joint_geometry import palm_frame
from handkit.hand.kinematics import forward_kinematics
from handkit.rotations import quat_to_rotmat


def joints_at(wrist, side="right", gesture="5"):
    return forward_kinematics(GESTURES[gesture], side=side)[0] + np.asarray(wrist, float)


def stream():
    a = record_from_kp3d(0, 0.0, "right", joints_at([10, 20, 500]), score=0.9, gesture="5")
    b = record_from_kp3d(0, 0.0, "left", joints_at([-10, 20, 500], "left"), score=0.8)
    nan = HandRecord(
        2, 2 / 30, "right", float("nan"), np.full((21, 3), np.nan), np.full(3, np.nan), np.full(4, np.nan)
    )
    return [[a, b], [], [nan]]


def test_record_from_kp3d_is_root_relative_with_the_palm_quaternion():
    j = joints_at([10, 20, 500], gesture="C")
    rec = record_from_kp3d(3, 0.1, "right", j)
    np.testing.assert_array_equal(rec.wrist, [10, 20, 500])
    np.testing.assert_array_equal(rec.kp3d_rel[0], 0.0)
    np.testing.assert_allclose(rec.kp3d, j)
    np.testing.assert_allclose(quat_to_rotmat(rec.quat), palm_frame(j, "right"), atol=1e-12)
    assert rec.is_finite and rec.gesture is None
    with pytest.raises(ValueError, match="HandRecord.side"):
        HandRecord(0, 0.0, "unknown", 1.0, rec.kp3d_rel, rec.wrist, rec.quat)
    with pytest.raises(ValueError, match="HandRecord.kp3d_rel"):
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
        np.testing.assert_array_equal(got.kp3d_rel, want.kp3d_rel)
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
        (lambda o: o.update(kp3d_rel=o["kp3d_rel"][:20]), r":3: field 'kp3d_rel': expected shape \(21, 3\)"),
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


def test_version_1_0_files_with_the_joints_field_still_read(tmp_path):
    path = write_records(tmp_path / "s.jsonl", stream(), source="test")
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert lines[0]["version"] == "1.2" and "kp3d_rel" in lines[1] and "joints" not in lines[1]
    old = [lines[0] | {"version": "1.0"}] + [{("joints" if k == "kp3d_rel" else k): v for k, v in o.items()}
                                             for o in lines[1:]]
    path.write_text("".join(json.dumps(o) + "\n" for o in old))
    _, frames = read_records(path)
    for got, want in zip(frames[0], stream()[0]):
        np.testing.assert_array_equal(got.kp3d_rel, want.kp3d_rel)
        np.testing.assert_allclose(got.kp3d, want.kp3d)
    old[1]["joints"] = old[1]["joints"][:20]
    path.write_text("".join(json.dumps(o) + "\n" for o in old))
    with pytest.raises(ValueError, match=r":2: field 'joints': expected shape"):  # named as the file names it
        read_records(path)
    path.write_text("".join(json.dumps(o) + "\n" for o in lines[:1] + old[1:]))
    with pytest.raises(ValueError, match=r":2: missing field 'kp3d_rel'"):  # a 1.2 file has no 'joints'
        read_records(path)


def test_the_source_field_is_read_from_version_1_2_and_refused_in_older_files(tmp_path):
    recs = [[dataclasses.replace(r, source="shots/IMG_1.jpg") for r in stream()[0]]]
    path = write_records(tmp_path / "s.jsonl", recs)
    _, frames = read_records(path)
    assert [r.source for r in frames[0]] == ["shots/IMG_1.jpg"] * len(recs[0])
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    path.write_text("".join(json.dumps(o) + "\n" for o in [lines[0] | {"version": "1.1"}] + lines[1:]))
    with pytest.raises(ValueError, match=r":2: unknown field 'source'"):  # version 1.1 had no such field
        read_records(path)
    path.write_text("".join(json.dumps(o) + "\n" for o in lines[:1] + [lines[1] | {"source": 3}]))
    with pytest.raises(ValueError, match=r":2: field 'source' must be a file name"):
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
    with pytest.raises(ValueError, match=r"holds 3 samples, 0.2 s at 10 frames/s: longer than .*select one sequence"):
        records_from_dataset(read_dataset(tmp_path / "toy"), fps=10.0, max_duration_s=0.1)
    assert [len(f) for f in frames] == [1, 1, 1]
    assert [f[0].t for f in frames] == [0.0, 0.1, 0.2]
    np.testing.assert_allclose([f[0].wrist[0] for f in frames], [0.0, 10.0, 20.0])
    assert frames[1][0].gesture == "C" and frames[1][0].side == "right"
    np.testing.assert_allclose(frames[0][0].kp3d_rel, joints_at([0, 0, 0]), atol=1e-4)  # stored as float32


# --------------------------------------------------------------------------- stream timing
def timed_stream(n=5, fps=30.0, t0=0.0):
    """n frames, one right hand each, at the nominal times t0 + i / fps."""
    return [[record_from_kp3d(i, t0 + i / fps, "right", joints_at([i, 0, 500]))] for i in range(n)]


def edit_line(path, lineno, **fields):
    lines = path.read_text().splitlines()
    obj = json.loads(lines[lineno - 1])
    obj.update(fields)
    lines[lineno - 1] = json.dumps(obj)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        # one record at frame 5 000 000: refused at once, not read as five million frames
        ({"frame": 5_000_000, "t": 5_000_000 / 30}, r"s\.jsonl:4: frame 5000000 lies 166667 s into the stream"),
        ({"frame": 10**40, "t": 1.0}, r":4: frame 10{40} lies inf s into the stream"),
        ({"frame": 1900, "t": 1900 / 30}, r":4: frame 1900 comes 63.3.* s after the previous record \(frame 1\)"),
        ({"t": 7.0}, r":4: t = 7.0 s does not match frame 2, whose time is .* = 0.0666667 s"),
        ({"t": -0.5, "frame": 0}, r":4: field 't' must be a finite non-negative time"),
        ({"frame": 0, "t": 0.0}, r":4: frame 0 comes after frame 1; frames must not decrease"),
        ({"t": 0.03}, r":4: t = 0.03 s comes after t = 0.0333.* s; times must not decrease"),
    ],
)
def test_absurd_or_inconsistent_timing_is_refused_naming_file_and_line(tmp_path, fields, match):
    path = write_records(tmp_path / "s.jsonl", timed_stream())
    edit_line(path, 4, **fields)  # line 4 = frame 2
    with pytest.raises(ValueError, match=match):
        read_records(path)


def test_records_of_one_frame_share_its_time(tmp_path):
    a = record_from_kp3d(0, 0.0, "right", joints_at([0, 0, 500]))
    b = record_from_kp3d(0, 0.01, "left", joints_at([0, 0, 500], "left"))
    path = write_records(tmp_path / "s.jsonl", [[a, dataclasses.replace(b, t=0.0)]])
    edit_line(path, 3, t=0.01)
    with pytest.raises(ValueError, match=r":3: t = 0.01 s, but an earlier record of frame 0 has t = 0.0 s"):
        read_records(path)
    with pytest.raises(ValueError, match=r"frames\[0\]\[1\]: t = 0.01 s, but an earlier record"):
        write_records(tmp_path / "w.jsonl", [[a, b]])  # the writer refuses what the reader would
    assert not (tmp_path / "w.jsonl").exists()


def test_jitter_within_half_a_frame_is_accepted_and_the_header_sets_the_rate(tmp_path):
    frames = timed_stream(n=4, fps=10.0, t0=2.0)
    jittered = [[dataclasses.replace(r, t=r.t + 0.049)] for (r,) in frames]  # < half of 0.1 s
    path = write_records(tmp_path / "s.jsonl", jittered, fps=10.0, t0=2.0)
    header, got = read_records(path)
    assert header["fps"] == 10.0 and [f[0].t for f in got] == pytest.approx([2.049, 2.149, 2.249, 2.349])
    assert read_records(path, fps=10.0)[1][3][0].frame == 3
    with pytest.raises(ValueError, match=r"s\.jsonl:1: the stream was captured at fps 10 but is to be played at 30"):
        read_records(path, fps=30.0)
    # without the header's rate and start, the same times are refused at the default 30 Hz
    with pytest.raises(ValueError, match=r"t = 2\.049 s does not match frame 0"):
        write_records(tmp_path / "bad.jsonl", jittered)
    edit_line(path, 1, fps=0)
    with pytest.raises(ValueError, match=r":1: field 'fps' must be a finite positive number"):
        read_records(path)


def test_the_bounds_are_named_constants_and_overridable(tmp_path):
    long = [[]] * 10 + [[record_from_kp3d(10, 10 / 30, "right", joints_at([0, 0, 500]))]]
    path = write_records(tmp_path / "s.jsonl", long)
    assert len(read_records(path)[1]) == 11
    with pytest.raises(ValueError, match=r"MAX_RECORD_GAP_S / max_gap_s"):
        read_records(path, max_gap_s=0.2)
    with pytest.raises(ValueError, match=r"MAX_STREAM_DURATION_S / max_duration_s"):
        read_records(path, max_duration_s=0.2)
    assert MAX_STREAM_DURATION_S == 600.0 and MAX_RECORD_GAP_S == 60.0



@pytest.mark.parametrize(("quat", "match"), [
    ([5.0, 0.0, 0.0, 0.0], r":2: field 'quat' \[5.0, 0.0, 0.0, 0.0\] is not a unit quaternion \(norm 5\)"),
    ([0.0, 1.0, 0.0, 0.0], r":2: field 'quat' is \d+ deg from the palm frame of the record's own joints"),
])
def test_a_quaternion_that_is_no_rotation_or_contradicts_the_joints_is_refused(tmp_path, quat, match):
    path = write_records(tmp_path / "s.jsonl", stream())
    edit_line(path, 2, quat=quat)
    with pytest.raises(ValueError, match=match):
        read_records(path)


def test_a_quaternion_rounded_in_the_file_is_read_normalised(tmp_path):
    path = write_records(tmp_path / "s.jsonl", stream())
    q = stream()[0][0].quat
    edit_line(path, 2, quat=(np.asarray(q) * 1.0005).tolist())
    _, frames = read_records(path)
    np.testing.assert_allclose(frames[0][0].quat, q, atol=1e-12)
