"""handkit-teleop: circle on both arms, box carry success / scored failures, recorded streams, a gain
sweep through handkit-report teleop, and the fixed benchmark settings."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from handkit.capture.records import record_to_dict, write_records
from handkit.cli import report
from handkit.metrics.record import read_metrics
from handkit.teleop.mapping import MappingConfig
from handkit.teleop.pilots import move_pilot
from handkit.teleop.robot.baxter import ARM_KP
from handkit.teleop.run import teleop
from handkit.teleop.simlog import SimLog
from tests.conftest import compose_config


def run(tmp_path, name, *overrides):
    out = tmp_path / name
    cfg = compose_config("teleop", list(overrides), out)
    return teleop(cfg), out


@pytest.mark.parametrize("robot", ["baxter_inspire", "ur5_inspire"])
def test_circle_tracks_on_both_arms(tmp_path, robot):
    record, out = run(tmp_path, robot, f"robot={robot}", "scenario.duration_s=3")
    assert sorted(p.name for p in out.iterdir()) == [  # the run folder's marker; the plot's ledger (output guard)
        ".handkit-output.json", ".handkit-outputs.json", "config.yaml", "log.npz", "metrics.json", "trajectory.png"]
    assert read_metrics(out)["metrics"] == json.loads(json.dumps(record["metrics"]))
    m = record["metrics"]
    arms = ("left", "right") if robot == "baxter_inspire" else ("right",)
    assert [k.split("/")[0] for k in m if k.endswith("/track_mean_mm")] == list(arms)
    assert 0.5 < m["track_mean_mm"] < 20.0 and m["track_max_mm"] < 30.0
    assert 2.0 <= m["latency_ms"] < 200.0
    assert 0.0 < m["processing_mean_ms"] < 50.0
    for a in arms:  # the scripted pilot maps exactly onto the ideal path: the error is IK + servo
        assert m[f"{a}/mapping_max_mm"] < 1e-6
    assert m["counts/total"] == 0
    assert m["coverage"] == 1.0 and m["hands_missed"] == 0 and all(m[f"{a}/coverage"] == 1.0 for a in arms)
    assert m["e2e_mean_mm"] >= 0.0 and 0.0 <= m["e2e_latency_ms"] < 200.0
    bench = record["benchmark"]
    assert bench["robot"] == robot and bench["timestep"] == 0.002 and bench["gravcomp"] == 1.0
    assert bench["frame_rate"] == pytest.approx(30.0) and bench["cone"] == "elliptic"
    if robot == "baxter_inspire":
        np.testing.assert_allclose(bench["arm_kp"], ARM_KP)
        np.testing.assert_allclose(bench["arm_kv"], np.sqrt(ARM_KP))
    assert record["mapping"]["arms"] == list(arms)


def test_circle_recovers_after_a_dropout_and_a_swap_and_the_report_says_so(tmp_path):
    disturb = ["scenario.duration_s=6", "pilot.dropouts=[{start_s: 2.0, end_s: 3.0}]", "pilot.swaps=[[4.0, 4.5]]"]
    converge, _ = run(tmp_path, "converge", *disturb)
    m = converge["metrics"]
    for a in ("left", "right"):  # back within 10 mm of the pilot's path soon after each hold
        assert m[f"{a}/recoveries"] == 2 and m[f"{a}/unrecovered"] == 0 and m[f"{a}/recovery_max_s"] < 0.5
    assert m["counts/mapping_side_swap"] == 2 * 15 and m["counts/mapping_reanchored"] == 0
    clutch, _ = run(tmp_path, "reanchor", *disturb, "mapping.recovery=reanchor")
    c = clutch["metrics"]
    assert c["counts/mapping_reanchored"] == 4 and c["unrecovered"] >= 2  # the clutch drops the motion made while lost
    code = report.main(["teleop", str(tmp_path / "converge"), str(tmp_path / "reanchor"),
                         "--out", str(tmp_path / "reports")])
    assert code == 0
    table = (tmp_path / "reports" / "teleop_b8.md").read_text()
    assert "back on pilot path max s" in table
    # each row's settings line: recovery, then the measures the main table leaves out
    assert re.search(r"recovery reanchor, .*back on pilot path max s 0\.00; unrecovered holds 4;", table)
    assert re.search(r"recovery converge, .*back on pilot path max s 0\.\d+; unrecovered holds 0;", table)


def test_box_carry_succeeds_and_fails_scored_on_dropout_and_swap(tmp_path):
    ok, _ = run(tmp_path, "ok", "scenario=box_carry")
    assert ok["metrics"]["task/success"] is True and 5.0 < ok["metrics"]["task/time_to_success_s"] < 11.3
    assert ok["summary"]["task_details"]["slip_m"] < 0.01
    held = {k.split("/", 2)[2]: v for k, v in ok["metrics"].items() if k.startswith("contacts/box/")}
    assert {a.split("/")[0] for a, v in held.items() if v > 0} == {"left", "right"}  # both hands hold it
    assert sum(held.values()) > 2.0  # contact points per physics step, over the run
    log = SimLog.load(tmp_path / "ok" / "log.npz")
    assert log.contacts and all(k.startswith("box/") for k in log.contacts)  # saved with the log
    lost, _ = run(tmp_path, "lost", "scenario=box_carry", "pilot.dropouts=[{start_s: 3.0, end_s: 12.0}]")
    m = lost["metrics"]
    assert m["task/success"] is False and m["task/time_to_success_s"] is None
    assert m["counts/mapping_hand_missing"] == 2 * (round(11.3 * 30) + 1 - 90)  # both hands, t >= 3 s
    assert m["hands_missed"] == m["counts/mapping_hand_missing"]  # every lost hand is counted ...
    assert m["coverage"] == pytest.approx(90 / (round(11.3 * 30) + 1))  # ... and shows in the coverage
    swapped, out = run(tmp_path, "swap", "scenario=box_carry", "pilot.swaps=[[4.5, 6.0]]")
    assert swapped["metrics"]["task/success"] is False
    assert swapped["metrics"]["counts/mapping_rotation_step_clamped"] > 0  # the mirrored palms flip
    assert read_metrics(out)["metrics"]["task/success"] is False


def test_cup_insertion_succeeds_and_fails_scored_on_dropout(tmp_path):
    ok, _ = run(tmp_path, "ok", "scenario=cup_insertion")
    assert ok["metrics"]["task/success"] is True and ok["metrics"]["task/time_to_success_s"] > 0
    lost, _ = run(tmp_path, "lost", "scenario=cup_insertion", "pilot.dropouts=[{start_s: 2.0, end_s: 11.0}]")
    assert lost["metrics"]["task/success"] is False and lost["metrics"]["counts/mapping_hand_missing"] > 0


def test_recorded_stream_drives_the_robot_like_the_live_pilot(tmp_path):
    frames = move_pilot("figure8", MappingConfig(), duration_s=2.0, noise_mm=1.0, seed=4)
    path = write_records(tmp_path / "pilot.jsonl", frames, pilot="figure8")
    recorded, rec_dir = run(tmp_path, "recorded", "pilot=recorded", f"pilot.path={path}", "scenario=figure8")
    live, live_dir = run(tmp_path, "live", "scenario=figure8", "scenario.duration_s=2", "pilot.noise_mm=1.0",
                         "seed=4")
    assert recorded["pilot"] == "recorded" and recorded["summary"]["frames"] == 61
    a, b = SimLog.load(rec_dir / "log.npz"), SimLog.load(live_dir / "log.npz")
    for arm in ("left", "right"):
        np.testing.assert_allclose(a.arms[arm].frame_pos_target, b.arms[arm].frame_pos_target, atol=1e-12)
    assert recorded["metrics"]["track_mean_mm"] == pytest.approx(live["metrics"]["track_mean_mm"])
    assert "left/mapping_mean_mm" not in recorded["metrics"]  # no ideal path for a recorded hand


def test_gain_sweep_from_the_command_line_scales_the_robot_path_and_reports(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "handkit.cli.teleop", "-m", "mapping.kp=0.5,2", "robot=ur5_inspire",
           "scenario.duration_s=2.5", f"hydra.sweep.dir={sweep}"]
    done = subprocess.run(cmd, cwd=Path(__file__).resolve().parents[2], capture_output=True, text=True, timeout=300,
                          check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    runs = [sweep / f"{i}_circle_scripted" for i in range(2)]
    records = [read_metrics(r) for r in runs]
    assert [r["mapping"]["kp"] for r in records] == [[0.5] * 3, [2.0] * 3]
    logs = [SimLog.load(r / "log.npz") for r in runs]
    spans = [np.ptp(lg.arms["right"].frame_pos_target, axis=0) for lg in logs]
    np.testing.assert_allclose(spans[1][1:], 4.0 * spans[0][1:], rtol=1e-9)  # y-z circle, 4x wider
    assert all(r["metrics"]["right/mapping_max_mm"] < 1e-6 for r in records)
    assert records[1]["metrics"]["track_mean_mm"] > records[0]["metrics"]["track_mean_mm"]
    assert report.main(["teleop", str(sweep), "--out", str(tmp_path / "rep")]) == 0
    table = (tmp_path / "rep" / "teleop_b8.md").read_text()
    assert "| 0_circle_scripted" in table and "kp=0.5 ko=1" in table and "kp=2 ko=1" in table
    assert "paper B (Table B-VIII)" in table and (tmp_path / "rep" / "teleop_trajectory_01.png").is_file()
    assert "wrote" in capsys.readouterr().out


def test_benchmark_settings_are_checked_against_the_model(tmp_path):
    with pytest.raises(ValueError, match=r"benchmark\.impratio: the config says 5.0"):
        run(tmp_path, "bad", "benchmark.impratio=5.0")
    with pytest.raises(ValueError, match=r"benchmark\.arm_kp"):
        run(tmp_path, "bad_kp", "robot.arm_kp=[1, 2, 3, 4, 5, 6, 7]")
    with pytest.raises(ValueError, match=r"pilot\.dropouts\[0\]"):
        run(tmp_path, "bad_drop", "pilot.dropouts=[{start_s: 1.0}]")
    with pytest.raises(ValueError, match="box_carry needs a left and a right arm"):
        run(tmp_path, "bad_arm", "scenario=box_carry", "robot=ur5_inspire")


def test_render_writes_frames_or_skips_cleanly(tmp_path, caplog):
    record, out = run(tmp_path, "render", "render=true", "render_frames=2", "render_size=[64,48]",
                      "robot=ur5_inspire", "scenario.duration_s=2")
    names = record["summary"]["rendered_frames"]
    if names:  # a headless GL context (EGL / OSMesa) was available
        assert names == ["frame_00.png", "frame_01.png"] and all((out / n).stat().st_size > 0 for n in names)
    else:
        assert "render skipped" in caplog.text


def right_stream(duration_s=2.0):
    return move_pilot("circle", MappingConfig(arms=("right",)), duration_s=duration_s)


def test_degenerate_hands_hold_the_arm_and_the_run_writes_its_log(tmp_path):
    frames = right_stream()
    degenerate = [10, 11, 30, 45]
    for k, i in enumerate(degenerate):
        r = frames[i][0]
        j = np.zeros((21, 3)) if k % 2 else r.kp3d_rel.copy()
        if k % 2 == 0:
            j[17] = 0.5 * j[5]  # wrist, index MCP and little MCP on a line
        frames[i] = [dataclasses.replace(r, kp3d_rel=j, quat=np.array([1.0, 0.0, 0.0, 0.0]))]
    path = write_records(tmp_path / "degenerate.jsonl", frames)
    record, out = run(tmp_path, "run", "pilot=recorded", f"pilot.path={path}", "robot=ur5_inspire")
    m = read_metrics(out)["metrics"]
    assert (out / "log.npz").is_file() and record["summary"]["frames"] == 61
    assert m["counts/mapping_hand_degenerate"] == len(degenerate) and m["counts/mapping_hand_nan"] == 0
    assert m["hands_missed"] == len(degenerate) and m["coverage"] == pytest.approx(1 - len(degenerate) / 61)
    np.testing.assert_array_equal(np.flatnonzero(SimLog.load(out / "log.npz").arms["right"].frame_hold), degenerate)


def test_absurd_recorded_stream_is_refused_before_simulating(tmp_path):
    frames = right_stream()
    r = frames[-1][0]
    frames[-1] = [dataclasses.replace(r, frame=5_000_000, t=5_000_000 / 30)]
    path = write_records(tmp_path / "absurd.jsonl", frames[:-1])
    with path.open("a") as f:
        f.write(json.dumps(record_to_dict(frames[-1][0])) + "\n")
    with pytest.raises(ValueError, match=rf"{path.name}:62: frame 5000000 lies .* past the longest stream"):
        run(tmp_path, "absurd", "pilot=recorded", f"pilot.path={path}", "robot=ur5_inspire")
    assert not (tmp_path / "absurd" / "log.npz").exists()
    at_60 = move_pilot("circle", MappingConfig(arms=("right",)), duration_s=2.0, fps=60.0)
    rated = write_records(tmp_path / "rated.jsonl", at_60, fps=60.0)  # the loop runs at 30 Hz
    with pytest.raises(ValueError, match="captured at fps 60 but is to be played at 30"):
        run(tmp_path, "rated", "pilot=recorded", f"pilot.path={rated}", "robot=ur5_inspire")


def test_empty_short_and_all_missing_streams_give_a_clear_error_or_a_scored_failure(tmp_path, caplog):
    header_only = write_records(tmp_path / "empty.jsonl", [])
    with pytest.raises(ValueError, match="pilot=recorded: the stream holds no frame"):
        run(tmp_path, "empty", "pilot=recorded", f"pilot.path={header_only}", "robot=ur5_inspire")
    short = write_records(tmp_path / "short.jsonl", right_stream()[:10])
    with pytest.raises(ValueError, match=r"the stream holds 10 frame\(s\) .* scoring needs at least 47"):
        run(tmp_path, "short", "pilot=recorded", f"pilot.path={short}", "robot=ur5_inspire")
    nan = [[dataclasses.replace(r, wrist=np.full(3, np.nan)) for r in f] for f in right_stream()]
    _, out = run(tmp_path, "nan", "pilot=recorded", f"pilot.path={write_records(tmp_path / 'nan.jsonl', nan)}",
                      "robot=ur5_inspire")
    m = read_metrics(out)["metrics"]
    assert m["coverage"] == 0.0 and m["hands_missed"] == 61 and m["counts/mapping_hand_nan"] == 61
    assert "no control frame had a usable hand" in caplog.text
