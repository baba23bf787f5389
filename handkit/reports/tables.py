"""Comparison tables: collect runs' metrics files, put the papers' rows beside ours, write
Markdown, LaTeX and CSV through pandas. One builder function per table; ``handkit.reports.registry.REPORTS`` names them.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd

from handkit.metrics.record import METRICS_FILE, read_metrics
from handkit.reports.paper_numbers import POSE3D_ABLATION_FIG9, POSE3D_ABLATION_LABELS
from handkit.reports.plots import plot_pck_curves


def collect_runs(paths: Iterable[str | os.PathLike]) -> list[dict[str, Any]]:
    """Metrics records of every run under ``paths`` (run folders, sweep folders or metrics files)."""
    records = []
    for p in map(Path, paths):
        files = [p] if p.is_file() else sorted(p.rglob(METRICS_FILE))
        if not files:
            raise FileNotFoundError(f"{p}: no {METRICS_FILE} found")
        for f in files:
            rec = read_metrics(f)
            rec["run_dir"] = str(f.parent)
            records.append(rec)
    return records


def _cell(v: Any) -> str:
    """Markdown cell: floats to 3 decimals, missing values empty."""
    if v is None or (not isinstance(v, str) and pd.isna(v)):
        return ""
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def write_table(df: pd.DataFrame, out_dir: Path, name: str, title: str, notes: list[str]) -> list[Path]:
    """Write ``name``.md (title, table, notes), ``name``.tex and ``name``.csv into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    md = [f"# {title}", "", df.map(_cell).to_markdown(index=False, disable_numparse=True), ""]
    md += [f"- {n}" for n in notes]
    paths = [out_dir / f"{name}.md", out_dir / f"{name}.tex", out_dir / f"{name}.csv"]
    paths[0].write_text("\n".join(md) + "\n")
    paths[1].write_text(df.to_latex(index=False, float_format="%.3f", na_rep="--", caption=title, label=f"tab:{name}", escape=True))
    df.to_csv(paths[2], index=False)
    return paths


def pose3d_ablation(records: list[dict[str, Any]], out_dir: Path, stage: str = "test") -> list[Path]:
    """Paper A Fig. 9 ablation: one row per run, the paper's 3D PCK beside ours, a mean-pose row,
    and a PCK-curve plot (``pose3d_ablation.png``)."""
    rows, curves = [], {}
    order = list(POSE3D_ABLATION_FIG9)
    records = sorted(records, key=lambda r: order.index(r["experiment"]) if r["experiment"] in order else len(order))
    protocol = records[0].get("protocol", {}) if records else {}
    names = {r.get("protocol", {}).get("name") for r in records}
    if len(names) > 1:
        raise ValueError(f"runs were scored by different protocols {sorted(map(str, names))}; report them separately")
    for rec in records:
        m = rec["metrics"].get(stage)
        if m is None:
            raise ValueError(f"{rec['run_dir']}: metrics file has no {stage!r} stage")
        exp = rec["experiment"]
        label = POSE3D_ABLATION_LABELS.get(exp, exp)
        rows.append(
            {
                "model": label,
                "cascade": "yes" if rec["summary"]["model"].get("cascade") else "no",
                "bone loss": "yes" if rec["summary"]["loss"].get("use_bone_loss") else "no",
                "AUC 20-50mm (ours)": m.get("auc_20_50"),
                "PCK@20mm (ours)": m.get("pck@20"),
                "mean EPE mm (ours)": m.get("mean_epe_mm"),
                "median EPE mm (ours)": m.get("median_epe_mm"),
                "3D PCK (paper, FreiHAND)": POSE3D_ABLATION_FIG9.get(exp),
                "steps": rec["summary"].get("global_step"),
                "params (M)": rec["summary"].get("parameters", 0) / 1e6,
            }
        )
        if stage in rec.get("curves", {}):
            curves[label] = rec["curves"][stage]
    ref = next((r for r in records if f"{stage}/mean_pose" in r["metrics"]), None)
    if ref is not None:
        m = ref["metrics"][f"{stage}/mean_pose"]
        rows.append(
            {
                "model": "mean pose (training-set mean)",
                "cascade": "",
                "bone loss": "",
                "AUC 20-50mm (ours)": m.get("auc_20_50"),
                "PCK@20mm (ours)": m.get("pck@20"),
                "mean EPE mm (ours)": m.get("mean_epe_mm"),
                "median EPE mm (ours)": m.get("median_epe_mm"),
            }
        )
        if f"{stage}/mean_pose" in ref.get("curves", {}):
            curves["mean pose"] = ref["curves"][f"{stage}/mean_pose"]
    df = pd.DataFrame(rows).astype({"steps": "Int64"})
    datasets = sorted({r["dataset"] for r in records})
    notes = [
        f"ours: {stage} split of {', '.join(datasets)}; protocol `{protocol.get('name')}`, alignment `{protocol.get('alignment')}` "
        f"(root `{protocol.get('root_joint')}`, scale bone `{protocol.get('scale_bone')}`), "
        "AUC over 20-50 mm in 15 thresholds, per-keypoint EvalUtil averaging (handkit.metrics.pose3d).",
        "paper: Fig. 9 of paper A, trained and tested on FreiHAND at full size; ours are the runs listed, "
        "so compare the ordering of the rows, not the absolute values, unless the data and preset match.",
        "runs: " + ", ".join(f"`{r['run_dir']}`" for r in records),
    ]
    paths = write_table(df, out_dir, "pose3d_ablation", "3DHandPoseNet ablation (paper A, Fig. 9)", notes)
    paths.append(plot_pck_curves(curves, out_dir / "pose3d_ablation.png", f"3D PCK ({stage} split)"))
    return paths
