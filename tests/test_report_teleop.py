"""Teleop report (Table B-VIII analogue, Fig. 9 trajectory plot) on fake run folders."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from handkit.metrics.record import write_metrics
from handkit.reports.teleop import LOG_FILE, teleop_table, trajectory_plot
from handkit.teleop.scoring import score_run

BENCH = {
    "arm_kp": [800, 800, 400, 400, 150, 150, 150],
    "gravcomp": True,
    "impratio": 10,
    "noslip_iterations": 10,
}


def fake_log(offset_m: float, delay_s: float, arms=("right",)) -> dict[str, np.ndarray]:
    """3 s log of a 10 cm circle at 500 Hz; the TCP lags ``delay_s`` and sits ``offset_m`` above the target."""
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
        }
    return log


def make_run(folder, scenario, log, benchmark=BENCH, task_result=None):
    folder.mkdir(parents=True)
    np.savez_compressed(folder / LOG_FILE, **log)
    record = {
        "kind": "teleop",
        "scenario": scenario,
        "pilot": "scripted",
        "mapping": {"kp": [1.5, 1.5, 1.0], "ko": 1.0, "kg": [1.0] * 6, "mirror": False},
        "benchmark": benchmark,
        "metrics": score_run(log, task_result=task_result),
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
    assert ours.loc["circle", "track mean mm"] == pytest.approx(5.0)
    assert ours.loc["circle", "track max mm"] == pytest.approx(5.0)
    assert ours.loc["circle", "latency ms"] == pytest.approx(0.0)
    assert ours.loc["box", "latency ms"] == pytest.approx(100.0)
    assert ours.loc["box", "success"] == "no" and pd.isna(ours.loc["circle", "success"])
    assert ours.loc["circle", "gains"] == "kp=(1.5, 1.5, 1) ko=1 kg=1"
    assert ours.loc["box", "clamps"] == 2 and ours.loc["box", "processing ms"] == pytest.approx(0.3)
    paper = df[df["run"].str.startswith("paper")]
    assert paper["track mean mm"].dropna().tolist() == [9.3] and paper["latency ms"].dropna().tolist() == [
        680.0
    ]
    assert sorted(paper["time to success s"].dropna()) == ["< 100", "< 90"]
    md = (tmp_path / "out" / "teleop_b8.md").read_text()
    assert "| circle" in md and "9.300" in md and '"gravcomp": true' in md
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
