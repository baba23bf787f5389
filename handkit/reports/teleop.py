"""Teleoperation report: the Table B-VIII analogue (paper B) from teleop runs' metrics files and a
commanded-vs-achieved trajectory plot like paper B's Fig. 9.

A teleop run folder holds ``metrics.json`` (``handkit.metrics.record`` envelope with ``kind:
"teleop"``, ``scenario``, ``pilot``, ``mapping``, ``benchmark`` and ``metrics`` = the flat dict of
:func:`handkit.teleop.scoring.score_run`) and the simulation log ``log.npz``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from handkit.reports.paper_numbers import TELEOP_TABLE_B8, TELEOP_TASK_LIMITS_S
from handkit.reports.tables import collect_runs, write_table
from handkit.teleop.scoring import log_arms

#: The simulation log a teleop run folder holds beside its metrics file.
LOG_FILE = "log.npz"
#: Mapping gains shown in the table's ``gains`` column (SPEC §6: k_p, k_o, k_g), when present.
GAIN_KEYS = ("kp", "ko", "kg")


def _disturbance(d: Mapping[str, Any]) -> str:
    """The pilot's injected disturbances in one cell: noise, jitter, dropouts, swaps ("" when none)."""
    parts = []
    if d.get("noise_mm"):
        parts.append(f"noise {d['noise_mm']:g} mm")
    if d.get("jitter_s"):
        parts.append(f"jitter {1000 * d['jitter_s']:g} ms")
    parts += [f"dropout {x.get('start_s', 0):g}-{x.get('end_s', 0):g} s" for x in d.get("dropouts") or []]
    parts += [f"swap {a:g}-{b:g} s" for a, b in d.get("swaps") or []]
    return ", ".join(parts)


def _gain(value: Any) -> str:
    """A gain as text: a scalar, or a per-axis list (one number when all entries are equal)."""
    if isinstance(value, (list, tuple)):
        if len(set(value)) == 1:
            return f"{value[0]:g}"
        return "(" + ", ".join(f"{v:g}" for v in value) + ")"
    return f"{value:g}"


def _gains(mapping: Mapping[str, Any]) -> str:
    """``"kp=(1.5, 1.5, 1) ko=1 kg=1"`` from a run's mapping config."""
    return " ".join(f"{k}={_gain(mapping[k])}" for k in GAIN_KEYS if k in mapping)


def _success(value: Any) -> str:
    """``task/success`` as yes / no, empty when the scenario has no success rule."""
    return "" if value is None else ("yes" if value else "no")


def distinct_benchmarks(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The distinct ``benchmark`` settings of ``records`` in first-seen order; raises if one lacks it."""
    distinct: list[dict[str, Any]] = []
    for rec in records:
        if "benchmark" not in rec:
            raise ValueError(f"{rec['run_dir']}: teleop metrics record has no 'benchmark' settings")
        if rec["benchmark"] not in distinct:
            distinct.append(rec["benchmark"])
    return distinct


def _paper_rows() -> list[dict[str, Any]]:
    """Paper B's teleoperation figures (Table B-VIII, SPEC §6) as table rows."""
    rows = [
        {
            "run": "paper B (Table B-VIII)",
            "scenario": "circle",
            "track mean mm": TELEOP_TABLE_B8["track_mean_mm"],
            "latency ms": TELEOP_TABLE_B8["latency_ms"],
        }
    ]
    for scenario, limit in TELEOP_TASK_LIMITS_S.items():
        rows.append(
            {
                "run": "paper B",
                "scenario": scenario,
                "success": "all trials",
                "time to success s": f"< {limit:g}",
            }
        )
    return rows


def teleop_b8(records: list[dict[str, Any]], out_dir: Path, mix_benchmarks: bool = False) -> list[Path]:
    """Table B-VIII analogue: one row per teleop run, paper B's rows below, and a trajectory plot
    (``teleop_trajectory_NN.png``) per run folder that holds a ``log.npz``.

    Runs scored with different fixed ``benchmark`` settings (servo gains, gravity compensation,
    contacts) are refused unless ``mix_benchmarks``; then a ``benchmark`` column numbers them.
    """
    if not records:
        raise ValueError("teleop report: no runs given")
    for rec in records:
        if rec.get("kind") != "teleop":
            raise ValueError(f"{rec['run_dir']}: not a teleop metrics record (kind={rec.get('kind')!r})")
    benchmarks = distinct_benchmarks(records)
    if len(benchmarks) > 1 and not mix_benchmarks:
        keys = sorted({k for b in benchmarks for k in b if any(b.get(k) != o.get(k) for o in benchmarks)})
        raise ValueError(
            f"teleop runs were scored with different benchmark settings (differing: {', '.join(keys)}); "
            "report them separately or pass mix_benchmarks=True"
        )
    rows, paths = [], []
    for i, rec in enumerate(records):
        m, run_dir = rec["metrics"], Path(rec["run_dir"])
        row = {
            "run": run_dir.name,
            "scenario": rec.get("scenario"),
            "pilot": rec.get("pilot"),
            "gains": _gains(rec.get("mapping", {})),
            "disturbance": _disturbance(rec.get("disturbance") or {}),
            "seed": rec.get("summary", {}).get("seed"),
            "track mean mm": m.get("track_mean_mm"),
            "track RMS mm": m.get("track_rms_mm"),
            "track max mm": m.get("track_max_mm"),
            "latency ms": m.get("latency_ms"),
            "processing ms": m.get("processing_mean_ms"),
            "success": _success(m.get("task/success")),
            "time to success s": m.get("task/time_to_success_s"),
            "clamps": m.get("counts/total"),
        }
        if len(benchmarks) > 1:
            row["benchmark"] = benchmarks.index(rec["benchmark"])
        if (run_dir / LOG_FILE).is_file():
            with np.load(run_dir / LOG_FILE) as log:
                png = trajectory_plot(
                    log,
                    out_dir / f"teleop_trajectory_{i:02d}.png",
                    title=f"{run_dir.name}: {row['scenario']}",
                )
            row["trajectory plot"] = png.name
            paths.append(png)
        rows.append(row)
    df = pd.DataFrame(rows + _paper_rows()).astype({"clamps": "Int64", "seed": "Int64"})
    notes = [
        (
            "ours: EE tracking error ||target - actual TCP|| after the warm-up, pooled over the arms; latency = "
            "best-fit shift of the achieved path (0-500 ms grid, 2 ms steps), mean over the arms; processing = mean "
            "wall time of mapping + IK per control frame (handkit.teleop.scoring)."
        ),
        (
            "paper: paper B, Table B-VIII (circle tracking: 9.3 mm, 0.68 s delay) and its task trials (box carry "
            "< 100 s, cup insertion < 90 s, all successful); the paper's robot and pilot are real, ours simulated."
        ),
    ]
    if len(benchmarks) == 1:
        notes.append(f"benchmark settings (all runs): `{json.dumps(benchmarks[0], sort_keys=True)}`")
    else:
        notes += [f"benchmark {j}: `{json.dumps(b, sort_keys=True)}`" for j, b in enumerate(benchmarks)]
    notes.append("runs: " + ", ".join(f"`{r['run_dir']}`" for r in records))
    return (
        write_table(
            df,
            out_dir,
            "teleop_b8",
            "Teleoperation tracking, latency and tasks (paper B, Table B-VIII)",
            notes,
        )
        + paths
    )


def teleop_table(
    run_dirs: Iterable[str | os.PathLike], out_dir: str | os.PathLike, mix_benchmarks: bool = False
) -> list[Path]:
    """:func:`teleop_b8` over the teleop runs found under ``run_dirs`` (run or sweep folders)."""
    return teleop_b8(collect_runs(run_dirs), Path(out_dir), mix_benchmarks=mix_benchmarks)


def trajectory_plot(log: Mapping[str, np.ndarray], out_png: str | os.PathLike, title: str = "") -> Path:
    """Paper B Fig. 9 style: commanded (target) vs achieved (TCP) EE position per axis over time,
    and the 3D path (equal axis scales), one row per arm; positions in mm in the robot base frame."""
    arms = log_arms(log)
    t = np.asarray(log["t"])
    fig = plt.figure(figsize=(14.0, 3.2 * len(arms)), dpi=110)
    for r, arm in enumerate(arms):
        cmd = np.asarray(log[f"{arm}/pos_target"]) * 1000.0
        ach = np.asarray(log[f"{arm}/pos_actual"]) * 1000.0
        for k, axis in enumerate("xyz"):
            ax = fig.add_subplot(len(arms), 4, 4 * r + k + 1)
            ax.plot(t, cmd[:, k], "--", color="tab:blue", linewidth=1.2, label="commanded")
            ax.plot(t, ach[:, k], "-", color="tab:red", linewidth=1.0, label="achieved")
            ax.set_xlabel("time (s)")
            ax.set_ylabel(f"{arm} {axis} (mm)")
            ax.grid(alpha=0.3)
            if k == 0:
                ax.legend(fontsize=7, loc="best")
        ax = fig.add_subplot(len(arms), 4, 4 * r + 4, projection="3d")
        ax.plot(*cmd.T, "--", color="tab:blue", linewidth=1.2)
        ax.plot(*ach.T, "-", color="tab:red", linewidth=1.0)
        both = np.concatenate([cmd, ach])
        mid, half = (both.max(0) + both.min(0)) / 2, max(np.ptp(both, axis=0).max() / 2, 1.0)
        ax.set(
            xlim=(mid[0] - half, mid[0] + half),
            ylim=(mid[1] - half, mid[1] + half),
            zlim=(mid[2] - half, mid[2] + half),
        )
        ax.set_xlabel("x (mm)", fontsize=7)
        ax.set_ylabel("y (mm)", fontsize=7)
        ax.set_zlabel("z (mm)", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_title(f"{arm} arm path", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
