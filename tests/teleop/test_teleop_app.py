"""handkit-teleop: circle on both arms, box carry success / scored failures, recorded streams, a gain
sweep through handkit-report teleop, and the fixed benchmark settings."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from handkit.cli import report
from handkit.cli.teleop import teleop
from handkit.metrics.record import read_metrics
from handkit.pipeline.records import write_records
from handkit.teleop.mapping import MappingConfig
from handkit.teleop.pilots import move_pilot
from handkit.teleop.robot.baxter import ARM_KP
from handkit.teleop.sim import load_log
from tests.conftest import compose_config


def run(tmp_path, name, *overrides):
    out = tmp_path / name
    cfg = compose_config("teleop", list(overrides), out)
    return teleop(cfg), out


@pytest.mark.parametrize("robot", ["baxter_inspire", "ur5_inspire"])
def test_circle_tracks_on_both_arms(tmp_path, robot):
    record, out = run(tmp_path, robot, f"robot={robot}", "scenario.duration_s=3")
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "log.npz", "metrics.json", "trajectory.png"]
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
    bench = record["benchmark"]
    assert bench["robot"] == robot and bench["timestep"] == 0.002 and bench["gravcomp"] == 1.0
    assert bench["frame_rate"] == pytest.approx(30.0) and bench["cone"] == "elliptic"
    if robot == "baxter_inspire":
        np.testing.assert_allclose(bench["arm_kp"], ARM_KP)
        np.testing.assert_allclose(bench["arm_kv"], np.sqrt(ARM_KP))
    assert record["mapping"]["arms"] == list(arms)


def test_box_carry_succeeds_and_fails_scored_on_dropout_and_swap(tmp_path):
    ok, _ = run(tmp_path, "ok", "scenario=box_carry")
    assert ok["metrics"]["task/success"] is True and 5.0 < ok["metrics"]["task/time_to_success_s"] < 11.3
    assert ok["summary"]["task_details"]["slip_m"] < 0.01
    lost, _ = run(tmp_path, "lost", "scenario=box_carry", "pilot.dropouts=[{start_s: 3.0, end_s: 12.0}]")
    m = lost["metrics"]
    assert m["task/success"] is False and m["task/time_to_success_s"] is None
    assert m["counts/mapping_hand_missing"] == 2 * (round(11.3 * 30) + 1 - 90)  # both hands, t >= 3 s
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
    a, b = load_log(rec_dir / "log.npz"), load_log(live_dir / "log.npz")
    for arm in ("left", "right"):
        np.testing.assert_allclose(a[f"{arm}/frame_pos_target"], b[f"{arm}/frame_pos_target"], atol=1e-12)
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
    logs = [load_log(r / "log.npz") for r in runs]
    spans = [np.ptp(lg["right/frame_pos_target"], axis=0) for lg in logs]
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
