"""Teleop report (Table B-VIII analogue, Fig. 9 trajectory plot) on fake run folders."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from handkit.metrics.record import write_metrics
from handkit.outputs import OutputError
from handkit.reports.teleop import LOG_FILE, teleop_table
from handkit.teleop.scoring import score_run
from handkit.teleop.snapshots import trajectory_plot

BENCH = {
    "arm_kp": [800, 800, 400, 400, 150, 150, 150],
    "gravcomp": True,
    "impratio": 10,
    "noslip_iterations": 10,
}


def fake_log(offset_m: float, delay_s: float, arms=("right",), held=()) -> dict[str, np.ndarray]:
    """3 s log of a 10 cm circle at 500 Hz; the TCP lags ``delay_s`` and sits ``offset_m`` above the
    target; the control frames ``held`` had no usable hand."""
    t = np.arange(1500) * 0.002
    frame_t = np.arange(90) / 30.0

    def path(s):
        return np.stack(
            [0.6 + 0.1 * np.cos(np.pi * s), np.zeros_like(s), 0.3 + 0.1 * np.sin(np.pi * s)], axis=-1
        )

    quat = np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1))
    log = {"t": t, "frame_t": frame_t, "counts/joint_velocity_clamped": np.array(2)}
    for a in arms:
        log |= {
            f"{a}/pos_target": path(t),
            f"{a}/pos_ik": path(t),
            f"{a}/pos_actual": path(t - delay_s) + [0.0, 0.0, offset_m],
            f"{a}/quat_target": quat,
            f"{a}/quat_ik": quat,
            f"{a}/quat_actual": quat,
            f"{a}/hand_target": np.zeros((t.size, 12)),
            f"{a}/hand_actual": np.zeros((t.size, 12)),
            f"{a}/frame_pos_target": path(frame_t),
            f"{a}/frame_compute_s": np.full(frame_t.size, 3e-4),
            f"{a}/frame_hold": np.isin(np.arange(frame_t.size), held).astype(float),
        }
    return log


def make_run(folder, scenario, log, benchmark=BENCH, task_result=None, ideal=False, pilot="scripted", extra=None,
             disturbance=None):
    folder.mkdir(parents=True)
    np.savez_compressed(folder / LOG_FILE, **log)
    arms = [k.split("/")[0] for k in log if k.endswith("/pos_target")]
    ideal_pos = {a: log[f"{a}/frame_pos_target"] for a in arms} if ideal else None
    record = {
        "kind": "teleop",
        "scenario": scenario,
        "pilot": pilot,
        "mapping": {"kp": [1.5, 1.5, 1.0], "ko": 1.0, "kg": [1.0] * 6, "mirror": False},
        "benchmark": benchmark,
        "metrics": score_run(log, ideal_pos=ideal_pos, task_result=task_result) | (extra or {}),
        "summary": {"frames": int(log["frame_t"].size), "seed": 0},
        "disturbance": disturbance or {},
    }
    write_metrics(folder, record)
    return folder


def test_teleop_table_two_runs_beside_paper(tmp_path):
    a = make_run(tmp_path / "runs" / "circle", "circle", fake_log(0.005, 0.0))
    b = make_run(
        tmp_path / "runs" / "box",
        "box_carry",
        fake_log(0.0, 0.1, arms=("left", "right")),
        task_result={"success": False, "time_to_success_s": None},
    )
    paths = teleop_table([a, b], tmp_path / "out")
    names = sorted(p.name for p in paths)
    assert names == [
        "teleop_b8.csv",
        "teleop_b8.md",
        "teleop_b8.tex",
        "teleop_trajectory_00.png",
        "teleop_trajectory_01.png",
    ]
    df = pd.read_csv(tmp_path / "out" / "teleop_b8.csv")
    ours = df[df["pilot"] == "scripted"].set_index("run")
    assert ours.loc["circle", "TCP vs command mean mm"] == pytest.approx(5.0)
    assert ours.loc["circle", "TCP vs command max mm"] == pytest.approx(5.0)
    assert ours.loc["circle", "command->TCP lag ms"] == pytest.approx(0.0)
    assert ours.loc["box", "command->TCP lag ms"] == pytest.approx(100.0)
    assert ours.loc["box", "success"] == "no" and pd.isna(ours.loc["circle", "success"])
    assert ours.loc["circle", "gains"] == "kp=(1.5, 1.5, 1) ko=1 kg=1"
    assert ours.loc["box", "clamps"] == 2 and ours.loc["box", "processing ms"] == pytest.approx(0.3)
    paper = df[df["run"].str.startswith("paper")]
    # the paper's end-to-end figures sit in the end-to-end columns, not beside our servo error
    assert paper["TCP vs pilot path mean mm (end-to-end)"].dropna().tolist() == [9.3]
    assert paper["pilot->TCP delay ms (end-to-end)"].dropna().tolist() == [680.0]
    assert paper["TCP vs command mean mm"].isna().all() and paper["command->TCP lag ms"].isna().all()
    assert sorted(paper["time to success s"].dropna()) == ["< 100", "< 90"]
    md = (tmp_path / "out" / "teleop_b8.md").read_text()
    assert "| circle" in md and "| 9.3 " in md and "| 680 " in md and "gravcomp=true" in md  # mm 1 decimal, ms integer
    header = next(line for line in md.splitlines() if line.startswith("| run"))
    assert header.count("|") - 1 == 10 and "gains" not in header  # the main columns; settings on a line per row
    assert any(n.startswith("`circle` (circle, scripted pilot): settings: gains kp=(1.5, 1.5, 1) ko=1 kg=1, "
                            "disturbance none") and "command->TCP lag ms 0;" in n
               for n in (line.removeprefix("- ") for line in md.splitlines()))
    assert (tmp_path / "out" / "teleop_trajectory_01.png").read_bytes()[:4] == b"\x89PNG"


def test_teleop_table_refuses_mixed_benchmarks(tmp_path):
    log = fake_log(0.002, 0.02)
    a = make_run(tmp_path / "a", "circle", log)
    b = make_run(tmp_path / "b", "circle", log, benchmark=BENCH | {"gravcomp": False})
    with pytest.raises(ValueError, match="differing: gravcomp"):
        teleop_table([a, b], tmp_path / "out")
    teleop_table([a, b], tmp_path / "out", mix_benchmarks=True)
    df = pd.read_csv(tmp_path / "out" / "teleop_b8.csv")
    assert df["benchmark"].dropna().tolist() == [0, 1]
    write_metrics(tmp_path / "c", {"task": "pose3d", "metrics": {}})
    with pytest.raises(ValueError, match="not a teleop metrics record"):
        teleop_table([tmp_path / "c"], tmp_path / "out")


def test_trajectory_plot_writes_png(tmp_path):
    out = trajectory_plot(fake_log(0.0, 0.05, arms=("left", "right")), tmp_path / "fig" / "traj.png")
    assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 10_000
    with pytest.raises(KeyError, match="no arm"):
        trajectory_plot({"t": np.zeros(3)}, tmp_path / "x.png")


def test_tables_show_coverage_and_missed_hands_beside_the_error(tmp_path):
    held = list(range(30, 60))  # a second of lost hands: the held target is tracked "well"
    a = make_run(tmp_path / "lost", "circle", fake_log(0.001, 0.0, arms=("left", "right"), held=held))
    b = make_run(tmp_path / "clean", "circle", fake_log(0.001, 0.0))
    teleop_table([a, b], tmp_path / "out")
    df = pd.read_csv(tmp_path / "out" / "teleop_b8.csv").set_index("run")
    assert df.loc["lost", "hand coverage %"] == pytest.approx(100.0 * (1 - 30 / 90))
    assert df.loc["lost", "missed hands"] == 60 and df.loc["clean", "missed hands"] == 0  # 30 frames x 2 arms
    assert df.loc["clean", "hand coverage %"] == pytest.approx(100.0)
    assert df.loc["lost", "TCP vs command mean mm"] == pytest.approx(1.0)
    cols = list(df.columns)
    assert cols.index("hand coverage %") + 2 == cols.index("TCP vs command mean mm")  # right beside it
    md = (tmp_path / "out" / "teleop_b8.md").read_text()
    assert "held the last command" in md


def test_an_old_metrics_file_gets_its_coverage_from_the_hold_counters(tmp_path):
    log = fake_log(0.001, 0.0) | {"counts/hold_command": np.array(9), "counts/missing_command": np.array(0)}
    del log["right/frame_hold"]
    run = make_run(tmp_path / "old", "circle", log)
    teleop_table([run], tmp_path / "out")
    row = pd.read_csv(tmp_path / "out" / "teleop_b8.csv").iloc[0]
    assert row["missed hands"] == 9 and row["hand coverage %"] == pytest.approx(90.0)


@pytest.mark.parametrize(("offset_m", "relation"), [(0.004, "<"), (0.02, ">")])
def test_paper_comparison_is_computed_from_the_rows(tmp_path, offset_m, relation):
    circle = make_run(tmp_path / "circle", "circle", fake_log(offset_m, 0.0), ideal=True)
    box = make_run(tmp_path / "box", "box_carry", fake_log(0.0, 0.0), task_result={"success": True,
                                                                                   "time_to_success_s": 8.0})
    cup = make_run(tmp_path / "cup", "cup_insertion", fake_log(0.0, 0.0), task_result={"success": True,
                                                                                       "time_to_success_s": 95.0})
    dropout = make_run(tmp_path / "box_dropout", "box_carry", fake_log(0.0, 0.0), task_result={"success": False},
                       disturbance={"dropouts": [{"start_s": 3.0, "end_s": 12.0}]})
    teleop_table([circle, box, cup, dropout], tmp_path / "out")
    df = pd.read_csv(tmp_path / "out" / "teleop_b8.csv").set_index("run")
    assert df.loc["circle", "TCP vs pilot path mean mm (end-to-end)"] == pytest.approx(1000 * offset_m)
    md = (tmp_path / "out" / "teleop_b8.md").read_text()
    assert f"end-to-end circle error, mm: ours (scripted pilot) {1000 * offset_m:.3g} (mean of 1 run(s)) {relation} paper 9.3" in md
    assert ("box_carry: 1/1 of our undisturbed runs succeeded within the paper's 100 s (paper: all trials) -> "
            "paper's result reproduced: yes (1 run(s) with injected disturbances not counted)") in md
    assert "cup_insertion: 0/1 of our undisturbed runs succeeded within the paper's 90 s" in md  # 95 s > 90 s
    assert "task order" not in md  # the paper gives upper bounds only: no ordering to compare
    assert "end to end from the pilot's hand" in md and "blind to the pilot's hand" in md


def test_closed_loop_runs_get_their_own_table_and_force_overwrites_foreign_files(tmp_path):
    extra = {"perception/hands_estimated": 80, "perception/hands_missed": 10, "perception/wrist_err_mean_mm": 12.5,
             "perception/pose_epe_mm": 20.0}
    run = make_run(tmp_path / "cl", "circle", fake_log(0.003, 0.0, held=range(10)), ideal=True,
                   pilot="closed_loop", extra=extra)
    out = tmp_path / "out"
    out.mkdir()
    (out / "teleop_b8.md").write_text("someone else's notes")
    with pytest.raises(OutputError, match="no handkit tool wrote it"):
        teleop_table([run], out)
    assert (out / "teleop_b8.md").read_text() == "someone else's notes"
    paths = teleop_table([run], out, force=True)
    assert {p.name for p in paths} >= {"teleop_b8.md", "teleop_closed_loop.md", "teleop_closed_loop.csv"}
    df = pd.read_csv(out / "teleop_closed_loop.csv").set_index("run")
    assert df.loc["cl", "perceived hands %"] == pytest.approx(100 * 80 / 90)
    assert df.loc["cl", "hand coverage %"] == pytest.approx(100 * 80 / 90) and df.loc["cl", "missed hands"] == 10
    assert df.loc["cl", "TCP vs pilot path mean mm (end-to-end)"] == pytest.approx(3.0)
    assert df.loc["paper B (Table B-VIII)", "TCP vs pilot path mean mm (end-to-end)"] == 9.3
    assert "ours (closed_loop pilot) 3 (mean of 1 run(s)) < paper 9.3" in (out / "teleop_closed_loop.md").read_text()
    teleop_table([run], out)  # now the files are ours: no force needed
