"""Comparison tables: collect runs' metrics files, put the papers' rows beside ours, write
Markdown, LaTeX and CSV through pandas. One builder function per table; ``handkit.reports.registry.REPORTS`` names them.

Shared by every builder: :func:`collect_runs` (bad metrics files are skipped with a warning),
:func:`select_runs` (the runs of the table's task that hold the fields it needs),
:func:`common_protocol` (refuses runs scored under different evaluation settings),
:func:`protocol_note`, :func:`ordering_note` and :func:`skipped_note` (the table's notes).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from handkit.metrics.record import METRICS_FILE, read_metrics
from handkit.outputs import atomic_output_file
from handkit.plots import REPORT_TOOL, plot_pck_curves
from handkit.reports.formats import format_cell
from handkit.reports.paper_numbers import (
    POSE3D_ABLATION_FIG9,
    POSE3D_ABLATION_FIG9_METRIC,
    POSE3D_ABLATION_LABELS,
)
from handkit.reports.seeds import (
    ORDER_RULE,
    Stat,
    group_labels,
    group_runs,
    order_step,
    per_seed,
    spread_columns,
    stat,
)
from handkit.reports.stamp import stamp_line

#: Keys of a recorded protocol (``record["protocol"]``) that change no reported number: the
#: protocol's label and the score threshold of the run's test figure. Every other key is compared.
PROTOCOL_DISPLAY_KEYS: dict[str, str] = {"name": "label", "figure_score": "test figure only"}


class RunRecords(list):
    """The records :func:`collect_runs` read, and ``skipped``: ``(file, reason)`` of the metrics
    files it could not use (the table builders count them in their notes)."""

    def __init__(self, records: Iterable[dict[str, Any]] = (), skipped: Iterable[tuple[str, str]] = ()):
        super().__init__(records)
        self.skipped: list[tuple[str, str]] = list(skipped)


def warn_skipped(where: str, reason: str) -> None:
    """Tell the user (stderr) that a run was left out of the table, and why."""
    print(f"warning: skipped {where}: {reason}", file=sys.stderr)


def collect_runs(paths: Iterable[str | os.PathLike]) -> RunRecords:
    """Metrics records of every run under ``paths`` (run folders, sweep folders or metrics files).

    A path that does not exist, or holds no metrics file, raises ``FileNotFoundError`` naming it. A
    metrics file that cannot be read or is no handkit record is skipped with a warning naming it
    and why (listed in ``.skipped``); when none is left, ``ValueError`` lists them all. Each record
    gets ``run_dir`` (its folder) and ``metrics_file``.
    """
    records, skipped, seen, total = RunRecords(), [], set(), 0
    for p in map(Path, paths):
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such run folder or metrics file")
        files = [p] if p.is_file() else sorted(p.rglob(METRICS_FILE))
        if not files:
            raise FileNotFoundError(f"{p}: no {METRICS_FILE} found in this folder or below it")
        for f in files:
            if f.resolve() in seen:
                continue
            seen.add(f.resolve())
            total += 1
            try:
                rec = read_metrics(f)
            except (OSError, ValueError) as e:
                reason = str(e).removeprefix(f"{f}: ")
                warn_skipped(str(f), reason)
                skipped.append((str(f), reason))
                continue
            rec["run_dir"] = str(f.parent)
            rec["metrics_file"] = str(f)
            records.append(rec)
    records.skipped = skipped
    if not records:
        raise ValueError(f"no usable metrics file among the {total} found: " + "; ".join(f"{f}: {r}" for f, r in skipped))
    return records


def run_where(rec: dict[str, Any], i: int) -> str:
    """The metrics file (or run folder) a record came from, for messages."""
    return str(rec.get("metrics_file") or rec.get("run_dir") or f"record #{i}")


def run_problem(rec: dict[str, Any], task: str, stage: str | None, required: Sequence[str]) -> str | None:
    """Why ``rec`` cannot be a row of a ``task`` table (None when it can)."""
    if rec.get("task") != task:
        kind = f"kind {rec['kind']!r}" if rec.get("kind") else f"task {rec.get('task')!r}"
        return f"{kind}, not a {task} run"
    missing = [k for k in required if rec.get(k) is None]
    if missing:
        return "the record lacks " + ", ".join(f"'{k}'" for k in missing)
    for k in ("protocol", "summary"):
        if k in required and not isinstance(rec[k], dict):
            return f"'{k}' is a {type(rec[k]).__name__}, not an object"
    if not isinstance(rec.get("metrics"), dict):
        return "the record has no 'metrics' object"
    if stage is not None and not isinstance(rec["metrics"].get(stage), dict):
        have = ", ".join(sorted(rec["metrics"])) or "none"
        return f"no {stage!r} stage in its metrics (stages: {have})"
    return None


def select_runs(records: Sequence[dict[str, Any]], table: str, task: str, stage: str | None,
                required: Sequence[str] = ("experiment", "dataset", "protocol", "summary"),
                accept: Callable[[dict[str, Any]], str | None] | None = None,
                ) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """The records a ``table`` of ``task`` runs can use, and every skipped ``(file, reason)``.

    A record is skipped (with a warning) when its ``task`` differs, it lacks a ``required`` field,
    it has no ``stage`` metrics, or ``accept(rec)`` returns a reason. The skipped list starts with
    the files :func:`collect_runs` could not read. No usable run left: ``ValueError``.
    """
    skipped = list(getattr(records, "skipped", []))
    runs = []
    for i, rec in enumerate(records):
        reason = run_problem(rec, task, stage, required)
        if reason is None and accept is not None:
            reason = accept(rec)
        if reason is None:
            runs.append(rec)
            continue
        warn_skipped(run_where(rec, i), reason)
        skipped.append((run_where(rec, i), reason))
    if not runs:
        raise ValueError(f"{table}: no usable {task} run among the {len(records) + len(getattr(records, 'skipped', []))} "
                         "metrics file(s) given: " + "; ".join(f"{f}: {r}" for f, r in skipped))
    return runs, skipped


def skipped_note(skipped: Sequence[tuple[str, str]], total: int) -> list[str]:
    """The notes line counting the runs left out of a table (none when nothing was skipped)."""
    if not skipped:
        return []
    return [f"skipped {len(skipped)} of {total} metrics file(s): "
            + "; ".join(f"`{f}` ({r})" for f, r in skipped)]


def _value(v: Any) -> str:
    """A protocol value in compact JSON (``[[20.0,50.0,15]]``, ``true``, ``null``)."""
    return json.dumps(v, separators=(",", ":"), sort_keys=True)


_ABSENT = "(not recorded)"


def common_protocol(runs: Sequence[dict[str, Any]], table: str) -> dict[str, Any]:
    """The evaluation protocol every run in ``runs`` was scored under (``record["protocol"]``).

    Every key except :data:`PROTOCOL_DISPLAY_KEYS` is compared, so a run evaluated with one key
    overridden (``protocol=rhd protocol.alignment=procrustes``) never shares a table with runs
    scored otherwise, whatever the protocol's name. Refusal: ``ValueError`` naming each differing
    key, its values and the runs holding each value.
    """
    keys = sorted({k for r in runs for k in (r.get("protocol") or {})} - set(PROTOCOL_DISPLAY_KEYS))
    diffs = []
    for k in keys:
        holders: dict[str, list[str]] = {}
        for r in runs:
            protocol = r.get("protocol") or {}
            holders.setdefault(_value(protocol[k]) if k in protocol else _ABSENT, []).append(str(r.get("run_dir")))
        if len(holders) > 1:
            groups = sorted(holders.items(), key=lambda g: (-len(g[1]), g[0]))  # the most common value first
            diffs.append(f"{k} = " + " vs ".join(f"{v} in {', '.join(dirs)}" for v, dirs in groups))
    if diffs:
        raise ValueError(
            f"{table}: the runs were scored under different evaluation protocols, so their numbers do not compare "
            f"in one table; report each protocol separately or re-evaluate them with one protocol "
            f"(handkit-eval protocol=...). Differing: " + "; ".join(diffs)
        )
    return dict(runs[0].get("protocol") or {}) if runs else {}


def protocol_note(runs: Sequence[dict[str, Any]]) -> str:
    """The notes line describing the full protocol of ``runs`` (checked by :func:`common_protocol`):
    every recorded key in compact JSON; a label-only key whose values differ lists them all."""
    keys = sorted({k for r in runs for k in (r.get("protocol") or {})})
    if not keys:
        return "protocol: no protocol settings recorded in the runs' metrics files."
    parts = []
    for k in keys:
        values = sorted({_value((r.get("protocol") or {}).get(k)) if k in (r.get("protocol") or {}) else _ABSENT
                         for r in runs})
        why = f" ({PROTOCOL_DISPLAY_KEYS[k]})" if k in PROTOCOL_DISPLAY_KEYS else ""
        parts.append(f"{k}={' | '.join(values)}{why}")
    return (f"protocol (record[\"protocol\"], every key; the same for all {len(runs)} run(s) except label-only "
            f"keys): `{', '.join(parts)}`")


def _order_text(labels: list[str], values: list[float]) -> str:
    """``"A < B = C"``: labels from the lowest value to the highest."""
    pairs = sorted(zip(values, labels), key=lambda p: p[0])
    text = pairs[0][1]
    for (prev, _), (v, label) in itertools.pairwise(pairs):
        text += (" = " if round(v, 6) == round(prev, 6) else " < ") + label
    return text


def ordering_note(what: str, items: Sequence[tuple[str, Any, Any]], subject: str = "row order",
                  seeds: dict[str, Sequence[float]] | None = None) -> str:
    """Whether the paper's ordering of rows reproduced in ours, computed from the numbers.

    ``items``: ``(row label, our value, the paper's value)``; rows lacking either number are left
    out, a label met twice takes the mean of our values. The line gives both orders (low to high),
    ``paper's order reproduced: yes / no`` and Spearman's rank correlation. ``subject`` names what
    is ordered (``"column order"`` when the items are one row's columns). ``seeds``: each row's
    per-seed values; where rows have two or more, each step of the paper's order (from one row to
    the next higher one) is judged against the seed spread by :func:`handkit.reports.seeds.order_step`.
    """
    ours: dict[str, list[float]] = {}
    paper: dict[str, float] = {}
    for label, o, p in items:
        if o is None or p is None or not math.isfinite(float(o)) or not math.isfinite(float(p)):
            continue
        ours.setdefault(label, []).append(float(o))
        paper[label] = float(p)
    labels = list(ours)
    if len(labels) < 2:
        return (f"{subject} by {what}: not compared ({len(labels)} row(s) with both our number and the "
                "paper's; at least 2 needed).")
    mine = [sum(ours[k]) / len(ours[k]) for k in labels]
    theirs = [paper[k] for k in labels]
    r_mine = pd.Series([round(v, 6) for v in mine]).rank(method="average")
    r_theirs = pd.Series([round(v, 6) for v in theirs]).rank(method="average")
    same = r_mine.tolist() == r_theirs.tolist()
    rho = r_mine.corr(r_theirs)
    rho_text = "undefined (all values tie)" if pd.isna(rho) else f"{rho:+.2f}"
    line = (f"{subject} by {what}, low to high: paper {_order_text(labels, theirs)}; ours {_order_text(labels, mine)}; "
            f"paper's order reproduced: {'yes' if same else 'no'} (Spearman rank correlation {rho_text}, "
            f"n = {len(labels)}).")
    if seeds and any(len(seeds.get(k, ())) > 1 for k in labels):
        by_paper = [labels[i] for i in sorted(range(len(labels)), key=lambda i: theirs[i])]
        steps = [(lo, hi, order_step(seeds.get(lo, ()), seeds.get(hi, ()))) for lo, hi in itertools.pairwise(by_paper)]
        counts = {k: sum(v == k for *_, (v, _) in steps) for k in ("reproduced", "reversed", "unresolved")}
        line += (" Against the seed spread (" + ORDER_RULE + "), each step of the paper's order: "
                 + "; ".join(f"{lo} < {hi}: {verdict} ({detail})" for lo, hi, (verdict, detail) in steps)
                 + f". {counts['reproduced']} of {len(steps)} steps reproduced beyond the spread, "
                 f"{counts['reversed']} reversed beyond it, {counts['unresolved']} not resolved by these seeds.")
    return line


def shown_frame(df: pd.DataFrame, formats: dict[str, str] | None = None) -> pd.DataFrame:
    """``df`` as text for Markdown / LaTeX: each column's numbers in its kind of :mod:`handkit.reports.formats`
    (``formats[column]``; floats of a column not named: 3 significant digits), missing cells empty."""
    formats = formats or {}
    unknown = sorted(set(formats) - set(df.columns))
    if unknown:
        raise ValueError(f"number formats name no column of the table: {', '.join(unknown)}")
    return pd.DataFrame({c: [format_cell(v, formats.get(c)) for v in df[c]] for c in df.columns}, columns=df.columns)


def csv_frame(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` at full precision for the CSV: a column of :class:`~handkit.reports.seeds.Stat` cells holds
    the mean; where a cell has more than one run, ``<column> std`` and ``<column> per seed`` (the values,
    ``;``-separated, in the order of the row's seeds) follow it."""
    out: dict[str, list[Any]] = {}
    for c in df.columns:
        cells = list(df[c])
        stat_cells = [v for v in cells if isinstance(v, Stat)]
        if not stat_cells:
            out[c] = cells
            continue
        out[c] = [v.mean if isinstance(v, Stat) else v for v in cells]
        if any(len(v.values) > 1 for v in stat_cells):
            out[f"{c} std"] = [v.std if isinstance(v, Stat) else None for v in cells]
            out[f"{c} per seed"] = [per_seed(v) if isinstance(v, Stat) else None for v in cells]
    return pd.DataFrame(out)


_TEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "±": r"$\pm$"}


def _tex_escape(text: str) -> str:
    """LaTeX text: the special characters escaped (one pass), ``±`` as ``$\\pm$``."""
    return re.sub(r"[\\&%$#_{}~^±]", lambda m: _TEX_SPECIAL[m.group()], str(text))


def write_table(df: pd.DataFrame, out_dir: Path, name: str, title: str, notes: list[str],
                force: bool = False, formats: dict[str, str] | None = None,
                md_columns: Sequence[str] | None = None) -> list[Path]:
    """Write ``name``.md (title, table, notes, the provenance stamp of :mod:`handkit.reports.stamp`),
    ``name``.tex (stamp as a comment) and ``name``.csv into ``out_dir``, each through the output guard
    (only files a handkit tool wrote are overwritten unless ``force``).

    Markdown and LaTeX show ``md_columns`` (default: all) with the number formats ``formats``
    (column -> kind of :mod:`handkit.reports.formats`); the CSV holds every column at full precision
    (:func:`csv_frame`)."""
    shown = shown_frame(df, formats)
    if md_columns is not None:
        shown = shown[list(md_columns)]
    stamp = stamp_line()
    md = [f"# {title}", "", shown.to_markdown(index=False, disable_numparse=True), ""]
    md += [f"- {n}" for n in notes]
    md += ["", stamp]
    tex = shown.map(_tex_escape).rename(columns=_tex_escape)
    texts = {
        "md": "\n".join(md) + "\n",
        "tex": f"% {stamp}\n" + tex.to_latex(index=False, na_rep="--", caption=title, label=f"tab:{name}", escape=False),
        "csv": csv_frame(df).to_csv(index=False),
    }
    paths = []
    for ext, text in texts.items():
        with atomic_output_file(out_dir / f"{name}.{ext}", REPORT_TOOL, force=force) as tmp:
            tmp.write_text(text, encoding="utf-8")
        paths.append(out_dir / f"{name}.{ext}")
    return paths


def _total(records: Sequence[dict[str, Any]]) -> int:
    """How many metrics files a builder was given (read ones and those collect_runs skipped)."""
    return len(records) + len(getattr(records, "skipped", []))


def is_backend_record(rec: dict[str, Any]) -> bool:
    """True for a ``handkit-eval backend=...`` record (a capture backend such as MediaPipe scored on
    the dataset), which is another method's row, not one of the project's runs."""
    return rec.get("backend") is not None or (rec.get("summary") or {}).get("evaluation") == "capture backend"


def backend_row_label(rec: dict[str, Any], m: dict[str, Any]) -> tuple[str, str]:
    """A backend record's row label (its label, method and the hands it found) and its notes line."""
    name = rec.get("label") or f"capture backend {rec.get('backend')}"
    method = rec.get("method") or (rec.get("summary") or {}).get("method")
    found, total = m.get("hands_matched"), m.get("hands_total")
    counted = found is not None and total is not None
    label = name + (f" [{method}]" if method else "") + (f", {found:.0f}/{total:.0f} hands found" if counted else "")
    summary = rec.get("summary") or {}
    what = summary.get("note") or "another method, with its own detector"
    rate = m.get("detection_rate")
    misses = (f"its numbers are over the {found:.0f} of {total:.0f} hands it found (detection rate {rate:.3f}); "
              f"the {m.get('hands_missed', total - found):.0f} missed hands are not in its averages"
              if counted and rate is not None else "the hands it missed are not counted in this record")
    return label, f"{label}: {what}; run on the full images (no ground-truth crop); {misses}."


def _mean_curve(group: Sequence[dict[str, Any]], stage: str) -> dict[str, list[float]] | None:
    """The group's mean PCK curve at ``stage`` and, over more than one run, its standard deviation
    (``pck_std``); None when a run lacks the curve or the runs' thresholds differ."""
    curves = [(r.get("curves") or {}).get(stage) for r in group]
    if any(not isinstance(c, dict) or c.get("pck_curve") is None for c in curves):
        return None
    if any(c["thresholds_mm"] != curves[0]["thresholds_mm"] for c in curves):
        return None
    values = np.asarray([c["pck_curve"] for c in curves], float)
    out = {"thresholds_mm": list(curves[0]["thresholds_mm"]), "pck_curve": values.mean(0).tolist()}
    if len(values) > 1:
        out["pck_std"] = values.std(0, ddof=1).tolist()
    return out


#: number formats of the ablation table's columns (kinds of handkit.reports.formats)
def _ablation_formats(stage: str) -> dict[str, str]:
    return {f"ours: AUC 20-50mm ({stage} split)": "frac", f"ours: PCK@20mm ({stage} split)": "frac",
            f"ours: mean EPE mm ({stage} split)": "mm", f"ours: median EPE mm ({stage} split)": "mm",
            POSE3D_ABLATION_FIG9_METRIC: "frac", "steps": "int", "params (M)": "sig3"}


def pose3d_ablation(records: list[dict[str, Any]], out_dir: Path, stage: str = "test", force: bool = False) -> list[Path]:
    """Paper A Fig. 9 ablation: one row per pose setting (other tasks are skipped; runs equal but for the
    seed are one row, mean ± std over them, :mod:`handkit.reports.seeds`), the paper's 3D PCK beside
    ours, a mean-pose row, and a PCK-curve plot with the seed spread as a band
    (``pose3d_ablation.png``). Runs scored under different protocols are refused
    (:func:`common_protocol`). ``force``: overwrite report files no handkit tool wrote."""
    runs, skipped = select_runs(records, "ablation", "Pose3DTask", stage)
    common_protocol(runs, "ablation")
    order = list(POSE3D_ABLATION_FIG9)
    groups = sorted(group_runs(runs), key=lambda g: (is_backend_record(g[0]), order.index(g[0]["experiment"])
                                                     if g[0]["experiment"] in order else len(order),
                                                     str(g[0].get("run_dir"))))
    ours_auc, ours_pck = f"ours: AUC 20-50mm ({stage} split)", f"ours: PCK@20mm ({stage} split)"
    ours_mean, ours_median = f"ours: mean EPE mm ({stage} split)", f"ours: median EPE mm ({stage} split)"
    keys = {ours_auc: "auc_20_50", ours_pck: "pck@20", ours_mean: "mean_epe_mm", ours_median: "median_epe_mm"}
    paper_col = POSE3D_ABLATION_FIG9_METRIC
    backend_notes, names = [], []
    for g in groups:
        if is_backend_record(g[0]):  # another method (e.g. MediaPipe): its own row, never an ablation row
            label, note = backend_row_label(g[0], g[0]["metrics"][stage])
            backend_notes.append(note)
            names.append(label)
        else:
            names.append(POSE3D_ABLATION_LABELS.get(g[0]["experiment"], g[0]["experiment"]))
    labels = group_labels(groups, names)
    rows, curves, ordering = [], {}, []
    seed_values: dict[str, list[float]] = {}
    for g, label in zip(groups, labels):
        rec, summary = g[0], g[0]["summary"]
        backend = is_backend_record(rec)
        params = summary.get("parameters")
        rows.append({
            "model": label,
            "cascade": "" if backend else ("yes" if (summary.get("model") or {}).get("cascade") else "no"),
            "bone loss": "" if backend else ("yes" if (summary.get("loss") or {}).get("use_bone_loss") else "no"),
            "data (ours)": Path(str(rec["dataset"])).name,
            **{col: stat(g, lambda r, k=k: r["metrics"][stage].get(k)) for col, k in keys.items()},
            paper_col: None if backend else POSE3D_ABLATION_FIG9.get(rec["experiment"]),
            "steps": None if backend else summary.get("global_step"),
            "params (M)": None if backend or params is None else params / 1e6,
        })
        if not backend:
            ordering.append((label, rows[-1][ours_auc].mean, POSE3D_ABLATION_FIG9.get(rec["experiment"])))
            seed_values[label] = rows[-1][ours_auc].finite
        if (curve := _mean_curve(g, stage)) is not None:
            curves[label] = curve
    ours = [i for i, g in enumerate(groups) if not is_backend_record(g[0])]
    baseline = next((i for i in ours if groups[i][0]["experiment"] == "pose3d_baseline"), ours[0] if ours else None)
    cells, seed_lines = spread_columns(groups, [r[ours_auc] for r in rows], baseline, "AUC 20-50mm")
    for col, values in cells.items():
        for row, v in zip(rows, values):
            row[col] = v
    ref = next((g for g in groups if all(isinstance(r["metrics"].get(f"{stage}/mean_pose"), dict) for r in g)), None)
    if ref is not None:
        rows.append({"model": "mean pose (training-set mean)", "cascade": "", "bone loss": "",
                     "data (ours)": Path(str(ref[0]["dataset"])).name,
                     **{col: stat(ref, lambda r, k=k: r["metrics"][f"{stage}/mean_pose"].get(k))
                        for col, k in keys.items()}})
        if (curve := _mean_curve(ref, f"{stage}/mean_pose")) is not None:
            curves["mean pose"] = curve
    df = pd.DataFrame(rows).astype({"steps": "Int64"})
    datasets = sorted({str(r["dataset"]) for r in runs})
    notes = [
        (f"ours: {stage} split of {', '.join(datasets)}; AUC of the 3D PCK curve over 20-50 mm in 15 thresholds, "
         "PCK at 20 mm and EPE, per-keypoint EvalUtil averaging (handkit.metrics.pose3d), all under the protocol "
         "below."),
        protocol_note(runs),
        ("paper: Fig. 9 of paper A gives one \"3D PCK\" per model, trained and tested on FreiHAND (the paper names "
         "3D PCK and its 20-50 mm AUC as its metrics but not the threshold of this figure); ours are the runs "
         "listed, so compare the ordering of the rows, not the absolute values, unless the data and preset match."),
        ordering_note("our AUC 20-50mm vs the paper's Fig. 9 3D PCK", ordering, seeds=seed_values),
        *seed_lines,
        *([(f"baseline row: {labels[baseline]}; the PCK plot draws each row's mean curve with a band of ± one "
           "standard deviation over its seeds.")] if cells and baseline is not None else []),
        *backend_notes,
        *skipped_note(skipped, _total(records)),
        "runs: " + ", ".join(f"`{r['run_dir']}`" for g in groups for r in g),
    ]
    paths = write_table(df, out_dir, "pose3d_ablation", "3DHandPoseNet ablation (paper A, Fig. 9)", notes, force=force,
                        formats=_ablation_formats(stage))
    paths.append(plot_pck_curves(curves, out_dir / "pose3d_ablation.png", f"3D PCK ({stage} split)", force=force))
    return paths
