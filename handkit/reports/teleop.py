"""Teleoperation report: the Table B-VIII analogue (paper B) from teleop runs' metrics files, a
closed-loop (perception pilot) table, and a commanded-vs-achieved trajectory plot like paper B's Fig. 9.

A teleop run folder holds ``metrics.json`` (``handkit.metrics.record`` envelope with ``kind:
"teleop"``, ``scenario``, ``pilot``, ``mapping``, ``benchmark`` and ``metrics`` = the flat dict of
:func:`handkit.teleop.scoring.score_run`) and the simulation log ``log.npz``.

Column names say what each number measures, because ours and the paper's are different things:
``TCP vs command`` is our simulated robot against its commanded target (IK + servo error, blind to
the pilot's hand), ``TCP vs pilot path`` our robot against the pilot's ideal human-scaled path (end
to end: perception + mapping + IK + servo; only where that path is known), and the paper's figure
is the end-to-end circle-tracking error of its real system. Every error sits beside the hand
coverage and the missed-hand count: a held frame keeps the last target, which the robot tracks
well, so lost hands would otherwise look like good tracking. The recovery columns say how the
mapping came back after held frames (``converge`` / ``reanchor``), the longest time until the
command was back within 10 mm of the pilot's path, and the holds after which it never was.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from handkit.reports.formats import format_cell
from handkit.reports.paper_numbers import TELEOP_MEASURES, TELEOP_TABLE_B8, TELEOP_TASK_LIMITS_S
from handkit.reports.seeds import RULE, SEEDS_COL, Stat, group_runs, run_seed, seeds_label, versus_baseline
from handkit.reports.tables import collect_runs, run_where, skipped_note, warn_skipped, write_table
from handkit.teleop.simlog import LOG_FILE, SimLog
from handkit.teleop.snapshots import trajectory_plot

#: Mapping gains shown in the table's ``gains`` column (SPEC §6: k_p, k_o, k_g), when present.
GAIN_KEYS = ("kp", "ko", "kg")
#: Column names: each says what its number measures (see the module docstring).
COL_COVERAGE = "hand coverage %"
COL_MISSED = "missed hands"
COL_CMD_MEAN = "TCP vs command mean mm"
COL_CMD_RMS = "TCP vs command RMS mm"
COL_CMD_MAX = "TCP vs command max mm"
COL_E2E_MEAN = "TCP vs pilot path mean mm (end-to-end)"
COL_LAG = "command->TCP lag ms"
COL_DELAY = "pilot->TCP delay ms (end-to-end)"
COL_FILTER = "pilot filter"
COL_CAPTURE_TCP = "capture->TCP ms (perception + compute + delay)"
COL_RECOVERY = "recovery"
COL_RECOVERY_MAX = "back on pilot path max s"
COL_UNRECOVERED = "unrecovered holds"
#: The paper's circle row and the scenario it is compared with.
PAPER_CIRCLE_SCENARIO = "circle"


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


def hand_coverage(rec: Mapping[str, Any]) -> tuple[float | None, int | None]:
    """(coverage in [0, 1], missed hands) of a teleop record: the ``coverage`` / ``hands_missed``
    of :func:`handkit.teleop.scoring.score_run`, or for a run scored before those existed, from its
    hold / missing-command counters, its frame count and its arms; (None, None) when unknown."""
    m = rec.get("metrics", {})
    if m.get("coverage") is not None and m.get("hands_missed") is not None:
        return float(m["coverage"]), int(m["hands_missed"])
    frames = (rec.get("summary") or {}).get("frames")
    arms = [k.split("/")[0] for k in m if k.endswith("/track_mean_mm")]
    if frames and arms and "counts/hold_command" in m and "counts/missing_command" in m:
        missed = int(m["counts/hold_command"]) + int(m["counts/missing_command"])
        return (frames * len(arms) - missed) / (frames * len(arms)), missed
    return None, None


def _percent(value: float | None) -> float | None:
    return None if value is None else 100.0 * value


def _number(value: Any) -> float | None:
    """A finite float, or None."""
    if value is None or isinstance(value, (bool, str)):
        return None
    value = float(value)
    return value if np.isfinite(value) else None


def _arm_mean(m: Mapping[str, Any], key: str) -> float | None:
    """Mean over the arms of ``<arm>/<key>`` (None when no arm has it)."""
    values = [m[f"{a}/{key}"] for a in ("left", "right") if m.get(f"{a}/{key}") is not None]
    return float(np.mean(values)) if values else None


def _pilot_filter(mapping: Mapping[str, Any]) -> str:
    """The mapping's pilot-signal filter in one cell: "none", or the One Euro settings with the
    wrist filter's measured step lag (to 90 % of a 100 mm step at 30 frames/s)."""
    if not mapping.get("filter"):
        return "none"
    from handkit.capture.filters import OneEuroFilter, step_response_lag_s

    cutoff, beta = float(mapping["filter_min_cutoff_hz"]), float(mapping["filter_beta_mm"])
    lag = step_response_lag_s(lambda: OneEuroFilter(cutoff, beta, float(mapping["filter_d_cutoff_hz"])), 30.0, 100.0)
    return f"One Euro {cutoff:g} Hz, beta {beta:g}/(mm/s), step lag {1000 * lag:.0f} ms"


def _paper_rows() -> list[dict[str, Any]]:
    """Paper B's teleoperation figures (Table B-VIII, SPEC §6) as table rows, in the columns that
    measure what the paper measured (its end-to-end error and delay; no servo-only figure)."""
    rows = [
        {
            "run": "paper B (Table B-VIII)",
            "scenario": PAPER_CIRCLE_SCENARIO,
            COL_E2E_MEAN: TELEOP_TABLE_B8["track_mean_mm"],
            COL_DELAY: TELEOP_TABLE_B8["latency_ms"],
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


def _relation(ours: float, paper: float) -> str:
    return "<" if round(ours, 6) < round(paper, 6) else (">" if round(ours, 6) > round(paper, 6) else "=")


def _circle_vs_paper(ours: list[dict[str, Any]]) -> list[str]:
    """Per pilot kind: the mean end-to-end circle error and delay of our circle rows against the
    paper's (``<`` / ``>`` / ``=``), or why they were not compared."""
    circle = [r for r in ours if r.get("scenario") == PAPER_CIRCLE_SCENARIO]
    pilots = list(dict.fromkeys(str(r.get("pilot") or "?") for r in circle))
    parts = []
    for col, paper_key, what in ((COL_E2E_MEAN, "track_mean_mm", "end-to-end circle error, mm"),
                                 (COL_DELAY, "latency_ms", "end-to-end delay, ms")):
        paper = TELEOP_TABLE_B8[paper_key]
        found = []
        for pilot in pilots:
            values = [v for v in (_number(r.get(col)) for r in circle if str(r.get("pilot") or "?") == pilot)
                      if v is not None]
            if values:
                mean = float(np.mean(values))
                found.append(f"ours ({pilot} pilot) {mean:.3g} (mean of {len(values)} run(s)) "
                             f"{_relation(mean, paper)} paper {paper:g}")
        parts.append(f"{what}: " + (", ".join(found) if found else
                                    f"not compared (no {PAPER_CIRCLE_SCENARIO} run with a known pilot path)"))
    return parts


def paper_comparison_notes(rows: list[dict[str, Any]]) -> list[str]:
    """One note line comparing our rows with the paper's, computed from the table rows: the circle
    runs' mean end-to-end error and delay against the paper's (``<`` / ``>``; "not compared" when no
    run has the end-to-end figure), and for each task whether the paper's result (every trial
    succeeded within its limit) reproduced over our undisturbed runs. The paper gives only upper
    bounds for the tasks, so there is no task ordering to compare; runs with injected disturbances
    (dropouts, swaps, noise) are failure tests and are counted apart.
    """
    ours = [r for r in rows if not str(r["run"]).startswith("paper")]
    parts = _circle_vs_paper(ours)
    for scenario, limit in TELEOP_TASK_LIMITS_S.items():
        runs = [r for r in ours if r.get("scenario") == scenario and not r.get("disturbance")]
        disturbed = sum(1 for r in ours if r.get("scenario") == scenario and r.get("disturbance"))
        apart = f" ({disturbed} run(s) with injected disturbances not counted)" if disturbed else ""
        if not runs:
            parts.append(f"{scenario}: not compared (no undisturbed run){apart}")
            continue
        ok = sum(1 for r in runs if r.get("success") == "yes"
                 and (_number(r.get("time to success s")) or np.inf) < limit)
        parts.append(f"{scenario}: {ok}/{len(runs)} of our undisturbed runs succeeded within the paper's {limit:g} s "
                     f"(paper: all trials) -> paper's result reproduced: {'yes' if ok == len(runs) else 'no'}{apart}")
    return ["ours vs the paper (computed from the rows above): " + "; ".join(parts) + "."]


#: the B-VIII table's columns in Markdown / LaTeX (the CSV holds every column)
MAIN_COLUMNS = ["run", "scenario", "pilot", COL_COVERAGE, COL_CMD_MEAN, COL_E2E_MEAN, COL_DELAY, COL_CAPTURE_TCP,
                "success", "time to success s"]
#: number formats (kinds of handkit.reports.formats) of the teleop tables' columns
FORMATS = {"fingertip err mean mm": "mm", COL_COVERAGE: "pct", COL_MISSED: "int", COL_CMD_MEAN: "mm",
           COL_CMD_RMS: "mm", COL_CMD_MAX: "mm", COL_E2E_MEAN: "mm", COL_LAG: "ms", COL_DELAY: "ms",
           COL_CAPTURE_TCP: "ms", COL_RECOVERY_MAX: "s", COL_UNRECOVERED: "int", "processing ms": "sig3",
           "time to success s": "s", "clamps": "int", "perceived hands %": "pct", "perception missed hands": "int",
           "wrist err mean mm": "mm", "pose EPE mm": "mm", "command vs pilot path mean mm": "mm",
           "perception ms/frame": "ms", "seed": "int"}
#: the measures a row's notes line gives beside the main table (column -> text before the value)
DETAIL_COLUMNS = (COL_MISSED, COL_CMD_RMS, COL_CMD_MAX, COL_LAG, "fingertip err mean mm", COL_RECOVERY_MAX,
                  COL_UNRECOVERED, "processing ms", "clamps")


def select_teleop(records: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """The teleop records (``kind: "teleop"``) and every skipped ``(file, reason)`` (warned on stderr,
    starting with the files :func:`collect_runs` could not read); none left: ``ValueError``."""
    runs, skipped = [], list(getattr(records, "skipped", []))
    for i, rec in enumerate(records):
        if rec.get("kind") == "teleop":
            runs.append(rec)
            continue
        reason = f"not a teleop metrics record (kind={rec.get('kind')!r}, task={rec.get('task')!r})"
        warn_skipped(run_where(rec, i), reason)
        skipped.append((run_where(rec, i), reason))
    if not runs:
        raise ValueError(f"teleop report: no usable teleop run among the {len(records) + len(getattr(records, 'skipped', []))} "
                         "metrics file(s) given: " + "; ".join(f"{f}: {r}" for f, r in skipped))
    return runs, skipped


def _run_row(rec: dict[str, Any], benchmarks: list[dict[str, Any]]) -> dict[str, Any]:
    """One run's row: every setting and measure (the CSV's columns)."""
    m = rec["metrics"]
    coverage, missed = hand_coverage(rec)
    row = {
        "run": Path(rec["run_dir"]).name,
        "scenario": rec.get("scenario"),
        "pilot": rec.get("pilot"),
        "gains": _gains(rec.get("mapping", {})),
        "disturbance": _disturbance(rec.get("disturbance") or {}),
        COL_FILTER: _pilot_filter(rec.get("mapping") or {}),
        "finger mapping": (rec.get("mapping") or {}).get("mode"),
        "fingertip err mean mm": m.get("fingers/tip_err_mean_mm"),
        "seed": rec.get("summary", {}).get("seed"),
        COL_COVERAGE: _percent(coverage),
        COL_MISSED: missed,
        COL_CMD_MEAN: m.get("track_mean_mm"),
        COL_CMD_RMS: m.get("track_rms_mm"),
        COL_CMD_MAX: m.get("track_max_mm"),
        COL_E2E_MEAN: m.get("e2e_mean_mm"),
        COL_LAG: m.get("latency_ms"),
        COL_DELAY: m.get("e2e_latency_ms"),
        COL_CAPTURE_TCP: m.get("capture_to_tcp_ms"),
        COL_RECOVERY: (rec.get("mapping") or {}).get("recovery"),
        COL_RECOVERY_MAX: m.get("recovery_max_s"),
        COL_UNRECOVERED: m.get("unrecovered"),
        "processing ms": m.get("processing_mean_ms"),
        "success": _success(m.get("task/success")),
        "time to success s": m.get("task/time_to_success_s"),
        "clamps": m.get("counts/total"),
    }
    if len(benchmarks) > 1:
        row["benchmark"] = benchmarks.index(rec["benchmark"])
    return row


#: the text columns of a row (taken from its first run: equal over a seed group but for the seed)
_TEXT_COLUMNS = ("run", "scenario", "pilot", "gains", "disturbance", COL_FILTER, "finger mapping", COL_RECOVERY,
                 "benchmark")


def _group_row(rows: list[dict[str, Any]], seeds: list[int | None]) -> dict[str, Any]:
    """A seed group's row: the text of its first run, each number a :class:`Stat` over its runs, the
    successes counted (``"2/3"``) where the group has more than one run."""
    out: dict[str, Any] = {}
    for col in rows[0]:
        if col in _TEXT_COLUMNS:
            out[col] = rows[0][col]
        elif col == "success":
            done = [r["success"] for r in rows if r["success"]]
            out[col] = (done[0] if len(rows) == 1 else f"{done.count('yes')}/{len(done)} yes") if done else ""
        elif col == "seed":
            out[col] = rows[0][col] if len(rows) == 1 else " ".join("?" if s is None else str(s) for s in seeds)
        else:
            out[col] = Stat(tuple(None if r[col] is None else float(r[col]) for r in rows), tuple(seeds))
    return out


def _value_text(value: Any, col: str) -> str:
    text = format_cell(value, FORMATS.get(col))
    return text or "n/a"


def _settings_line(row: dict[str, Any], group: list[dict[str, Any]], plots: list[str]) -> str:
    """A row's settings and the measures the main table leaves out, in one notes line."""
    seeds = ", ".join("?" if run_seed(r) is None else str(run_seed(r)) for r in group)
    parts = [f"gains {row['gains'] or 'n/a'}", f"disturbance {row['disturbance'] or 'none'}",
             f"{COL_FILTER} {row[COL_FILTER]}", f"finger mapping {row['finger mapping'] or 'n/a'}",
             f"recovery {row[COL_RECOVERY] or 'n/a'}", f"seed{'s' if len(group) > 1 else ''} {seeds}"]
    if "benchmark" in row:
        parts.append(f"benchmark {row['benchmark']}")
    measures = "; ".join(f"{col} {_value_text(row[col], col)}" for col in DETAIL_COLUMNS)
    where = ", ".join(f"`{r['run_dir']}`" for r in group)
    return (f"`{row['run']}` ({row['scenario']}, {row['pilot']} pilot): settings: " + ", ".join(parts)
            + f"; more measures: {measures}" + (f"; trajectory plot(s): {', '.join(plots)}" if plots else "")
            + f"; run folder(s): {where}.")


def _baseline_cells(groups: list[list[dict[str, Any]]], rows: list[dict[str, Any]]) -> tuple[dict[str, list[str]], list[str]]:
    """With repeated runs: the ``runs (seeds)`` column and each row's ``TCP vs command mean mm`` against
    its scenario's baseline row (the scenario's first undisturbed row, else its first row)."""
    if all(len(g) == 1 for g in groups):
        return {}, [("one run per row (n=1): no seed spread; repeat a run with seed=0,1,2 (handkit-teleop -m ... "
                    "seed=0,1,2) for mean ± std over seeds.")]
    col = f"vs scenario baseline: {COL_CMD_MEAN}"
    base: dict[Any, int] = {}
    for i, row in enumerate(rows):
        if row["scenario"] not in base or (row["disturbance"] == "" and rows[base[row["scenario"]]]["disturbance"]):
            base[row["scenario"]] = i
    cells = {SEEDS_COL: [seeds_label(g) for g in groups],
             col: [versus_baseline(row[COL_CMD_MEAN], rows[base[row["scenario"]]][COL_CMD_MEAN],
                                   i == base[row["scenario"]], higher_is_better=False, places=1)
                   for i, row in enumerate(rows)]}
    note = (f"seeds: runs equal in every recorded setting but the seed (metrics record without results + config.yaml "
            f"without seed and output paths) form one row: numbers are mean ± sample standard deviation over its "
            f"runs, `success` counts the runs that succeeded, seeds in `{SEEDS_COL}`, each run's value in the CSV's "
            f"`... per seed` columns. `{col}`: per scenario, the first undisturbed row is the baseline; {RULE}.")
    return cells, [note]


def _benchmark_text(bench: dict[str, Any]) -> str:
    """Fixed benchmark settings as ``key=value`` pairs (lists of equal numbers shortened)."""
    def value(v: Any) -> str:
        if isinstance(v, dict):
            return "(" + ", ".join(f"{k}={value(x)}" for k, x in sorted(v.items())) + ")"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, bool):
            return "true" if v else "false"
        return f"{v:.6g}" if isinstance(v, float) else str(v)
    return ", ".join(f"{k}={value(v)}" for k, v in sorted(bench.items()))


def teleop_b8(
    records: list[dict[str, Any]], out_dir: Path, mix_benchmarks: bool = False, force: bool = False
) -> list[Path]:
    """Table B-VIII analogue: one row per teleop setting (runs equal but for the seed are one row, mean ±
    std over them), paper B's rows below; Markdown / LaTeX show :data:`MAIN_COLUMNS`, each row's
    settings and other measures follow as a notes line, the CSV holds every column. A trajectory plot
    (``teleop_trajectory_NN.png``) per run folder that holds a ``log.npz``; with closed-loop
    (perception pilot) runs also the table ``teleop_closed_loop`` (:func:`closed_loop_rows`).
    Records of other tasks are skipped with a warning and a note; none left: ``ValueError``.

    Runs scored with different fixed ``benchmark`` settings (servo gains, gravity compensation,
    contacts) are refused unless ``mix_benchmarks``; then a ``benchmark`` column numbers them.
    Every file goes through the output guard; ``force`` overwrites files no handkit tool wrote.
    """
    total = len(records) + len(getattr(records, "skipped", []))
    records, skipped = select_teleop(records)
    benchmarks = distinct_benchmarks(records)
    if len(benchmarks) > 1 and not mix_benchmarks:
        keys = sorted({k for b in benchmarks for k in b if any(b.get(k) != o.get(k) for o in benchmarks)})
        raise ValueError(
            f"teleop runs were scored with different benchmark settings (differing: {', '.join(keys)}); "
            "report them separately or pass mix_benchmarks=True"
        )
    run_rows, plots, paths = {}, {}, []
    for i, rec in enumerate(records):
        run_dir = Path(rec["run_dir"])
        run_rows[rec["run_dir"]] = _run_row(rec, benchmarks)
        plots[rec["run_dir"]] = []
        if (run_dir / LOG_FILE).is_file():
            png = trajectory_plot(
                SimLog.load(run_dir / LOG_FILE),
                out_dir / f"teleop_trajectory_{i:02d}.png",
                title=f"{run_dir.name}: {rec.get('scenario')}",
                force=force,
            )
            plots[rec["run_dir"]].append(png.name)
            paths.append(png)
    groups = group_runs(records)
    rows = [_group_row([run_rows[r["run_dir"]] for r in g], [run_seed(r) for r in g]) for g in groups]
    for row, g in zip(rows, groups):
        row["trajectory plot"] = " ".join(p for r in g for p in plots[r["run_dir"]]) or None
    cells, seed_lines = _baseline_cells(groups, rows)
    for col, values in cells.items():
        for row, v in zip(rows, values):
            row[col] = v
    all_rows = rows + _paper_rows()
    df = pd.DataFrame(all_rows)
    main = ["run", "scenario", "pilot", *([SEEDS_COL] if cells else []), *MAIN_COLUMNS[3:], *list(cells)[1:],
            *(["benchmark"] if len(benchmarks) > 1 else [])]
    notes = [
        (
            f"ours, `{COL_COVERAGE}` / `{COL_MISSED}`: control frames (all of the run, warm-up included, pooled over "
            "the arms) whose command came from a usable pilot hand / that held the last command because the hand "
            "was missing, NaN, low-score or degenerate (the errors of held frames look good: the robot tracks a "
            "frozen target)."
        ),
        (
            f"ours, `{COL_CMD_MEAN}` (RMS, max): {TELEOP_MEASURES['ours_servo']}; `{COL_LAG}`: best-fit shift from "
            "the commanded to the achieved path (0-500 ms grid, 2 ms steps), mean over the arms."
        ),
        (
            f"ours, `{COL_E2E_MEAN}` / `{COL_DELAY}`: {TELEOP_MEASURES['ours_e2e']}; empty where the pilot's path "
            "is unknown (recorded / dataset pilots, task scenarios); the delay grid ends at 500 ms, below the "
            "paper's 680 ms. processing = mean wall time of mapping + IK per control frame (handkit.teleop.scoring)."
        ),
        (
            f"ours, `{COL_CAPTURE_TCP}`: what a live system would take from capture to the TCP: the perception's "
            "wall time per frame (closed loop: one frame alone; capture pilot: the chain's stages) + mapping and IK "
            f"per frame + `{COL_DELAY}` (the simulated clock does not wait for computation, so this adds it back); "
            "the paper's 680 ms is its real system's end-to-end delay."
        ),
        (
            "ours, `finger mapping`: f4 angle copy (angles), fingertip retargeting (vector) or gesture -> posture "
            "(semantic); `fingertip err mean mm`: the robot's fingertips against the pilot's mapped into the robot "
            "palm frame (handkit.teleop.retarget), over the mapped frames, both hands."
        ),
        (
            f"ours, `{COL_FILTER}`: the One Euro filter the mapping put on the pilot's wrist, palm orientation and "
            "finger angles (none: the paper's mapping, unfiltered), with the wrist filter's lag to 90 % of a "
            "100 mm step at 30 frames/s."
        ),
        (
            f"ours, `{COL_RECOVERY}`: the mapping's recovery after held frames (converge: keep the anchor and "
            "catch up at the step limits; reanchor: clutch, the pilot's motion while lost is dropped); "
            f"`{COL_RECOVERY_MAX}`: longest time from the first fresh command after a hold until the commanded "
            f"target is within 10 mm of the pilot's path; `{COL_UNRECOVERED}`: holds after which it never was "
            "(both only where the pilot's path is known)."
        ),
        (
            f"paper: paper B, Table B-VIII: {TELEOP_MEASURES['paper']} (9.3 mm, 0.68 s delay), put in the "
            "end-to-end columns; it has no servo-only figure. Its task trials: box carry < 100 s, cup insertion "
            "< 90 s, all successful. The paper's robot and pilot are real, ours simulated."
        ),
        *paper_comparison_notes(list(run_rows.values()) + _paper_rows()),
        *seed_lines,
        "each row's settings and the measures the table leaves out (the CSV has them all as columns):",
        *(_settings_line(row, g, [p for r in g for p in plots[r["run_dir"]]]) for row, g in zip(rows, groups)),
    ]
    if len(benchmarks) == 1:
        notes.append(f"benchmark settings (all runs): {_benchmark_text(benchmarks[0])}")
    else:
        notes += [f"benchmark {j}: {_benchmark_text(b)}" for j, b in enumerate(benchmarks)]
    notes += skipped_note(skipped, total)
    notes.append("runs: " + ", ".join(f"`{r['run_dir']}`" for r in records))
    paths = (
        write_table(
            df,
            out_dir,
            "teleop_b8",
            "Teleoperation tracking, latency and tasks (paper B, Table B-VIII)",
            notes,
            force=force,
            formats={c: k for c, k in FORMATS.items() if c in df.columns},
            md_columns=main,
        )
        + paths
    )
    closed = [rec for rec in records if rec.get("pilot") == "closed_loop"]
    if closed:
        paths += closed_loop_table(closed, out_dir, force=force)
    return paths


#: the closed-loop table's columns in Markdown / LaTeX (the CSV holds every column)
CLOSED_LOOP_MAIN = ["run", "perception", "perceived hands %", "wrist err mean mm", "pose EPE mm", COL_COVERAGE,
                    COL_CMD_MEAN, COL_E2E_MEAN, COL_DELAY, COL_CAPTURE_TCP]


def closed_loop_rows(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per closed-loop (perception pilot) run: the perception errors and how many hands it
    estimated, the hand coverage the mapping saw, and the robot's errors against the command and
    against the pilot's path; paper B's circle row last."""
    rows = []
    for rec in records:
        m = rec["metrics"]
        coverage, missed = hand_coverage(rec)
        estimated, lost = m.get("perception/hands_estimated"), m.get("perception/hands_missed")
        seen = None
        if estimated is not None and lost is not None and estimated + lost > 0:
            seen = estimated / (estimated + lost)
        rows.append({
            "run": Path(rec["run_dir"]).name,
            "scenario": rec.get("scenario"),
            "perception": rec.get("perception"),
            "gains": _gains(rec.get("mapping", {})),
            "seed": rec.get("summary", {}).get("seed"),
            "perceived hands %": _percent(seen),
            "perception missed hands": lost,
            "wrist err mean mm": m.get("perception/wrist_err_mean_mm"),
            "pose EPE mm": m.get("perception/pose_epe_mm"),
            COL_COVERAGE: _percent(coverage),
            COL_MISSED: missed,
            COL_CMD_MEAN: m.get("track_mean_mm"),
            "command vs pilot path mean mm": _arm_mean(m, "mapping_mean_mm"),
            COL_E2E_MEAN: m.get("e2e_mean_mm"),
            COL_DELAY: m.get("e2e_latency_ms"),
            "perception ms/frame": m.get("perception/ms_per_frame"),
            COL_CAPTURE_TCP: m.get("capture_to_tcp_ms"),
            COL_FILTER: _pilot_filter(rec.get("mapping") or {}),
            "wrist from": (rec.get("pilot_settings") or {}).get("wrist_from"),
            "network": rec.get("perception_network"),
        })
    rows.append({"run": "paper B (Table B-VIII)", "scenario": PAPER_CIRCLE_SCENARIO,
                 COL_E2E_MEAN: TELEOP_TABLE_B8["track_mean_mm"], COL_DELAY: TELEOP_TABLE_B8["latency_ms"]})
    return rows


def closed_loop_table(records: list[dict[str, Any]], out_dir: Path, force: bool = False) -> list[Path]:
    """``teleop_closed_loop`` md / tex / csv: :func:`closed_loop_rows` (Markdown / LaTeX: :data:`CLOSED_LOOP_MAIN`,
    the other columns in one notes line per run; the CSV: all) with notes on what each column measures."""
    rows = closed_loop_rows(records)
    df = pd.DataFrame(rows).astype(
        {"seed": "Int64", COL_MISSED: "Int64", "perception missed hands": "Int64"}
    )
    ours = [r | {"pilot": "closed_loop"} for r in rows if not str(r["run"]).startswith("paper")]
    parts = _circle_vs_paper(ours)
    untrained = sum(1 for r in ours if r.get("perception") == "untrained")
    rest = [c for c in df.columns if c not in CLOSED_LOOP_MAIN]
    notes = [
        ("perception (handkit.teleop.closed_loop): `perceived hands %` / `perception missed hands` = pilot hands the "
         "network + depth turned into a record, of the rendered ones; `wrist err` / `pose EPE` over the perceived "
         "hands, camera mm, against the rendered truth."),
        (f"`{COL_COVERAGE}` / `{COL_MISSED}`: control frames whose command came from a usable hand / that held "
         "(perception gave none, or an invalid one), all frames, pooled over the arms."),
        (f"`{COL_CMD_MEAN}`: {TELEOP_MEASURES['ours_servo']}; `command vs pilot path`: the commanded target against "
         "the pilot's ideal path (perception + mapping error), mean over the arms; "
         f"`{COL_E2E_MEAN}` / `{COL_DELAY}`: {TELEOP_MEASURES['ours_e2e']}."),
        f"paper: paper B, Table B-VIII: {TELEOP_MEASURES['paper']}.",
        "ours vs the paper (computed from the rows above): " + "; ".join(parts) + ".",
        "each run's settings and the measures the table leaves out (the CSV has them all as columns):",
        *(f"`{row['run']}`: " + "; ".join(f"{c} {_value_text(row.get(c), c)}" for c in rest) + "."
          for row in ours),
    ]
    if untrained:
        notes.append(f"{untrained} run(s) used an untrained stand-in network (perception = untrained): their "
                     "errors measure the loop, not a pose estimator.")
    notes.append("runs: " + ", ".join(f"`{r['run_dir']}`" for r in records))
    return write_table(df, out_dir, "teleop_closed_loop",
                       "Closed-loop teleoperation: perception pilot -> robot (paper B, Table B-VIII)", notes,
                       force=force, formats={c: k for c, k in FORMATS.items() if c in df.columns},
                       md_columns=CLOSED_LOOP_MAIN)


def teleop_table(
    run_dirs: Iterable[str | os.PathLike],
    out_dir: str | os.PathLike,
    mix_benchmarks: bool = False,
    force: bool = False,
) -> list[Path]:
    """:func:`teleop_b8` over the teleop runs found under ``run_dirs`` (run or sweep folders)."""
    return teleop_b8(collect_runs(run_dirs), Path(out_dir), mix_benchmarks=mix_benchmarks, force=force)
