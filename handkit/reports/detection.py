"""Detection tables from detection runs' metrics files, the papers' rows beside ours:

- ``detection``: paper A Table 1 / paper B Tables III-IV (AP@[.50:.95], AP@.5, AP@.75, frames/s),
- ``detection_sides``: paper A Table 2 (AP@0.5 of left, right and side-agnostic hands),
- ``fusion``: paper B Table V (one row per RGB-D input variant).

Each also writes ``<table>_examples.png``: the runs' test figures (detections with side labels),
one row per run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from handkit.outputs import OutputError, atomic_output_file
from handkit.plots import REPORT_TOOL
from handkit.reports.paper_numbers import (
    DETECTOR_EXPERIMENTS,
    DETECTOR_ROWS,
    DUALHANDS_AP50,
    EGOHANDS_AP,
    EGOHANDS_FPS,
    FUSION_AP,
    FUSION_LABELS,
    OXFORD_AP,
)
from handkit.reports.seeds import SEEDS_COL, Stat, group_labels, group_runs, seeds_label, spread_columns, stat
from handkit.reports.tables import (
    common_protocol,
    ordering_note,
    protocol_note,
    select_runs,
    skipped_note,
    write_table,
)

#: the figure :class:`handkit.tasks.detection.DetectionTask` writes into each run folder
EXAMPLES_FILE = "detections_test.png"
#: the experiment of the RGB-D input sweep (paper B Table V)
FUSION_EXPERIMENT = "det_fusion"


def _detection_runs(records: list[dict[str, Any]], table: str, stage: str,
                    accept=None) -> tuple[list[dict[str, Any]], list[tuple[str, str]], dict[str, Any]]:
    """The detection runs holding ``stage`` (others skipped with a warning), the skipped
    ``(file, reason)`` and the one evaluation protocol they share (every recorded key is compared:
    :func:`handkit.reports.tables.common_protocol` refuses a mix)."""
    runs, skipped = select_runs(records, table, "DetectionTask", stage, accept=accept)
    return runs, skipped, common_protocol(runs, table)


#: registered detector name -> the papers' row name
MODEL_ROWS = {"centernet": "CenterNet", "handdetnet": "HandDetNet", "duhandlocnet": "DuHandLocNet"}


def _fusion(rec: dict[str, Any]) -> Any:
    return ((rec.get("summary") or {}).get("data") or {}).get("fusion")


def _model_label(rec: dict[str, Any]) -> str:
    exp = rec.get("experiment") or ""
    name = ((rec.get("summary") or {}).get("model") or {}).get("name")
    base = DETECTOR_EXPERIMENTS.get(exp.removesuffix("_sides").removesuffix("_nobio"), MODEL_ROWS.get(name, exp))
    if exp.endswith("_sides"):
        base += " (2 classes L/R)"
    if exp.endswith("_nobio"):
        base += " (no L_b)"
    fusion = _fusion(rec)
    if fusion in FUSION_LABELS and fusion != "rgb":  # not the papers' RGB input: say which
        base += f" ({FUSION_LABELS[fusion]} input)"
    return base


def _data_label(rec: dict[str, Any]) -> str:
    return Path(str(rec.get("dataset", ""))).name


def _num(v: Any) -> str:
    return f"{v:g}" if isinstance(v, (int, float)) else str(v)


def _total(records: list[dict[str, Any]]) -> int:
    return len(records) + len(getattr(records, "skipped", []))


def _notes(runs: list[dict[str, Any]], stage: str, paper: str) -> list[str]:
    threads = sorted({int(r.get("speed", {}).get("threads", 0)) for r in runs if r.get("speed")})
    return [
        (f"ours: {stage} split of the dataset named in the row; COCO AP@[.50:.95], AP@.5, AP@.75 through "
         "torchmetrics + faster_coco_eval (VOC AP@.5 as in the Egohands paper), side-agnostic 'hand' AP unless a "
         "column says left / right; scored under the protocol below."),
        protocol_note(runs),
        (f"ours frames/s: eager PyTorch, batch 1, forward + max-pool decoding, on {threads or '?'} CPU thread(s) "
         "of the machine that trained the run; benchmarks/bench_detection_speed.py compares execution paths."),
        f"paper: {paper}; compare the ordering of rows, not absolute values, unless the data and preset match.",
    ]


def _tail(runs: list[dict[str, Any]], skipped: list[tuple[str, str]], records: list[dict[str, Any]]) -> list[str]:
    return [*skipped_note(skipped, _total(records)), "runs: " + ", ".join(f"`{r['run_dir']}`" for r in runs)]


def _examples_figure(runs: list[dict[str, Any]], out: Path, labels: list[str], force: bool = False) -> Path | None:
    """Stack the runs' test figures (one row each, with its label) into ``out`` (through the output guard)."""
    rows = []
    for rec, label in zip(runs, labels):
        path = Path(rec["run_dir"]) / EXAMPLES_FILE
        img = cv2.imread(str(path)) if path.is_file() else None
        if img is None:
            continue
        band = np.full((22, img.shape[1], 3), 255, np.uint8)
        cv2.putText(band, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        rows.append(np.vstack([band, img]))
    if not rows:
        return None
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    with atomic_output_file(out, REPORT_TOOL, force=force) as tmp:  # tmp keeps the suffix: cv2 picks PNG from it
        if not cv2.imwrite(str(tmp), np.vstack(rows)):
            raise OutputError(f"{out}: OpenCV could not write the image")
    return out


def _finish(paths: list[Path], runs: list[dict[str, Any]], out_dir: Path, name: str, labels: list[str],
            force: bool) -> list[Path]:
    fig = _examples_figure(runs, out_dir / f"{name}_examples.png", labels, force)
    return paths + ([fig] if fig else [])


def _groups(runs: list[dict[str, Any]], order_key) -> list[list[dict[str, Any]]]:
    """The runs as seed groups (:func:`handkit.reports.seeds.group_runs`), sorted by ``order_key`` of the first run."""
    return sorted(group_runs(runs), key=lambda g: (order_key(g[0]), str(g[0]["run_dir"])))


def _ours(group: list[dict[str, Any]], stage: str, key: str) -> Stat:
    return stat(group, lambda r: r["metrics"][stage].get(key))


def _add_columns(rows: list[dict[str, Any]], cells: dict[str, list[str]]) -> None:
    for col, values in cells.items():
        for row, v in zip(rows, values):
            row[col] = v


def detection_table(records: list[dict[str, Any]], out_dir: Path, stage: str = "test", force: bool = False) -> list[Path]:
    """Paper A Table 1 / paper B Tables III-IV: the papers' detector rows (Egohands and Oxford AP,
    frames/s), then one row per detection setting of ours (runs equal but for the seed are one row,
    mean ± std; AP@[.50:.95], AP@.5, AP@.75, VOC AP@.5, frames/s) in separate columns; other tasks
    are skipped, different protocols refused."""
    runs, skipped, protocol = _detection_runs(records, "detection", stage)
    paper_ego, paper_ox = "paper: Egohands AP@[.50:.95]", "paper: Oxford AP@[.50:.95]"
    paper_fps = "paper: frames/s (2x TITAN RTX)"
    ours = {"hand_ap": f"ours: AP@[.50:.95] ({stage} split)", "hand_ap50": f"ours: AP@.5 ({stage} split)",
            "hand_ap75": f"ours: AP@.75 ({stage} split)", "hand_voc_ap50": f"ours: VOC AP@.5 ({stage} split)"}
    ours_fps = "ours: frames/s (CPU, batch 1)"
    rows = [
        {"model": name, "source": "paper", "data": "Egohands / Oxford", paper_ego: EGOHANDS_AP.get(name),
         paper_ox: OXFORD_AP.get(name), paper_fps: EGOHANDS_FPS.get(name)}
        for name in DETECTOR_ROWS
    ]
    order = list(DETECTOR_EXPERIMENTS)
    groups = _groups(runs, lambda r: order.index(r["experiment"]) if r["experiment"] in order else len(order))
    labels = group_labels(groups, [_model_label(g[0]) for g in groups])
    mine = []
    for g, label in zip(groups, labels):
        params = g[0]["summary"].get("parameters")
        mine.append({"model": label, "source": "ours", "data": _data_label(g[0]),
                     **{col: _ours(g, stage, key) for key, col in ours.items()},
                     ours_fps: stat(g, lambda r: (r.get("speed") or {}).get("fps_batch1")),
                     "steps": g[0]["summary"].get("global_step"), "params (M)": None if params is None else params / 1e6})
    cells, seed_lines = spread_columns(groups, [r[ours["hand_ap"]] for r in mine], 0 if groups else None,
                                       "AP@[.50:.95]")
    _add_columns(mine, cells)
    columns = ["model", "source", "data", paper_ego, paper_ox, paper_fps, *ours.values(), ours_fps, "steps",
               "params (M)", *cells]
    df = pd.DataFrame(rows + mine, columns=columns).astype({"steps": "Int64"})
    oxford = protocol.get("protocol") == "oxford"
    paper_ap = OXFORD_AP if oxford else EGOHANDS_AP
    notes = _notes(runs, stage, "paper A Table 1 = paper B Table III (Egohands AP@[.50:.95], frames/s on 2x TITAN RTX) "
                   "and Table IV (Oxford AP@[.50:.95])")
    notes.append(ordering_note(f"our AP@[.50:.95] vs the paper's {'Oxford' if oxford else 'Egohands'} AP@[.50:.95] "
                               "(our rows that are one of the papers' detectors)",
                               [(label, row[ours["hand_ap"]].mean, paper_ap.get(label))
                                for row, label in zip(mine, labels)]))
    notes += seed_lines + ([f"baseline row: {labels[0]} (our first row)."] if cells else [])
    notes += _tail(runs, skipped, records)
    formats = {paper_ego: "frac", paper_ox: "frac", paper_fps: "int", **dict.fromkeys(ours.values(), "frac"),
               ours_fps: "fps", "steps": "int", "params (M)": "sig3"}
    paths = write_table(df, out_dir, "detection", "Hand detection (paper A Table 1, paper B Tables III-IV)", notes,
                        force=force, formats=formats)
    return _finish(paths, [g[0] for g in groups], out_dir, "detection", labels, force)


def _assigns_sides(rec: dict[str, Any]) -> str | None:
    """None for a run whose detector gives each hand a side (DuHandLocNet's body FK, or two classes
    left / right), else why it is left out of the sides table."""
    summary = rec.get("summary") or {}
    if (summary.get("model") or {}).get("name") == "duhandlocnet" or (summary.get("data") or {}).get("classes") == "sides":
        return None
    return "assigns no side (neither DuHandLocNet nor data.classes=sides)"


def detection_sides_table(records: list[dict[str, Any]], out_dir: Path, stage: str = "test",
                          force: bool = False) -> list[Path]:
    """Paper A Table 2: AP@0.5 of left hands, right hands and side-agnostic hands per run that assigns
    sides (one-class detectors without a body network are skipped), beside DuHandLocNet's DualHands
    figures in their own columns."""
    runs, skipped, _ = _detection_runs(records, "detection_sides", stage, accept=_assigns_sides)
    groups = _groups(runs, lambda r: 0)
    labels = group_labels(groups, [_model_label(g[0]) for g in groups])
    sides = ("left", "right", "hand")
    paper = {s: f"paper A Table 2: {s} AP@.5 (DualHands)" for s in sides}
    ours50 = {s: f"ours: {s} AP@.5 ({stage} split)" for s in sides}
    ours = {s: f"ours: {s} AP@[.50:.95] ({stage} split)" for s in sides}
    rows = [{"model": "DuHandLocNet", "source": "paper", "data": "DualHands",
             **{paper[s]: DUALHANDS_AP50[s] for s in sides}}]
    mine = [{"model": label, "source": "ours", "data": _data_label(g[0]),
             **{ours50[s]: _ours(g, stage, f"{s}_ap50") for s in sides},
             **{ours[s]: _ours(g, stage, f"{s}_ap") for s in sides}} for g, label in zip(groups, labels)]
    seeds = {SEEDS_COL: [seeds_label(g) for g in groups]} if any(len(g) > 1 for g in groups) else {}
    _add_columns(mine, seeds)
    df = pd.DataFrame(rows + mine, columns=["model", "source", "data", *paper.values(), *ours50.values(),
                                            *ours.values(), *seeds])
    notes = _notes(runs, stage, "paper A Table 2 (DuHandLocNet on DualHands)") + [
        ("left / right AP: a detection counts for a side when its assigned side (body FK point within the gate, "
         "else the class head) is that side; detectors without a side (one class, no body) are not listed."),
    ]
    notes += [ordering_note(f"left / right / hand AP@.5 of our {label} (`{g[0]['run_dir']}`"
                            + (f" and {len(g) - 1} more seed(s), means" if len(g) > 1 else "")
                            + ") vs the paper's DuHandLocNet on DualHands",
                            [(s, row[ours50[s]].mean, DUALHANDS_AP50[s]) for s in sides], subject="column order")
              for g, label, row in zip(groups, labels, mine)]
    if seeds:
        notes.append("seeds: runs equal in every recorded setting but the seed form one row, mean ± sample standard "
                     f"deviation over them (seeds in `{SEEDS_COL}`, each run's value in the CSV's `... per seed` "
                     "columns); the sides table compares columns, so no row is tested against another.")
    notes += _tail(runs, skipped, records)
    formats = {c: "frac" for c in [*paper.values(), *ours50.values(), *ours.values()]}
    paths = write_table(df, out_dir, "detection_sides", "Left / right hand AP@0.5 (paper A Table 2)", notes,
                        force=force, formats=formats)
    return _finish(paths, [g[0] for g in groups], out_dir, "detection_sides", labels, force)


def _fusion_run(rec: dict[str, Any]) -> str | None:
    """None for a fusion run (experiment det_fusion, or a depth / fused input variant), else why not."""
    fusion = _fusion(rec)
    if fusion not in FUSION_AP:
        return f"no known data.fusion input ({fusion!r}; one of {', '.join(FUSION_AP)})"
    if rec.get("experiment") != FUSION_EXPERIMENT and fusion == "rgb":
        return (f"not a fusion run (experiment {rec.get('experiment')!r} on the RGB input; fusion runs are "
                f"experiment={FUSION_EXPERIMENT} or a depth / fused input)")
    return None


def fusion_table(records: list[dict[str, Any]], out_dir: Path, stage: str = "test", force: bool = False) -> list[Path]:
    """Paper B Table V: one row per RGB-D input variant (the run's ``data.fusion``) of the fusion runs
    (others skipped), ours beside the paper's 3MHand AP@[.50:.95] / AP@.5 / AP@.75."""
    runs, skipped, _ = _detection_runs(records, "fusion", stage, accept=_fusion_run)
    order = list(FUSION_AP)
    groups = _groups(runs, lambda r: order.index(_fusion(r)))
    labels = group_labels(groups, [FUSION_LABELS[_fusion(g[0])] for g in groups])
    keys = {"hand_ap": "AP@[.50:.95]", "hand_ap50": "AP@.5", "hand_ap75": "AP@.75"}
    ours = {k: f"ours: {v} ({stage} split)" for k, v in keys.items()}
    paper = {k: f"paper B Table V: {v} (3MHand)" for k, v in keys.items()}
    rows = []
    for g, label in zip(groups, labels):
        rows.append({"input": label, "model": _model_label(g[0]), "data (ours)": _data_label(g[0]),
                     **{ours[k]: _ours(g, stage, k) for k in keys},
                     **{paper[k]: v for k, v in zip(keys, FUSION_AP[_fusion(g[0])])}})
    rgb = next((i for i, g in enumerate(groups) if _fusion(g[0]) == "rgb"), None)
    cells, seed_lines = spread_columns(groups, [r[ours["hand_ap"]] for r in rows], rgb, "AP@[.50:.95]")
    _add_columns(rows, cells)
    df = pd.DataFrame(rows, columns=["input", "model", "data (ours)", *ours.values(), *paper.values(), *cells])
    data = [r["summary"].get("data") or {} for r in runs]
    ranges = sorted({(d.get("d_min"), d.get("d_max")) for d in data}, key=str)
    notes = _notes(runs, stage, "paper B Table V (HandDetNet on 3MHand)") + [
        "depth working range (mm): " + ", ".join(f"{_num(a)}-{_num(b)}" for a, b in ranges) + "; near = bright (SPEC §3).",
        ordering_note("our AP@[.50:.95] vs the paper's 3MHand AP@[.50:.95] (one row per input)",
                      [(label, row[ours["hand_ap"]].mean, FUSION_AP[_fusion(g[0])][0])
                       for g, label, row in zip(groups, labels, rows)]),
    ]
    notes += seed_lines
    if cells:
        notes.append("baseline row: the RGB input." if rgb is not None else
                     "baseline row: none (no RGB-input run), so no row is tested.")
    notes += _tail(runs, skipped, records)
    formats = {c: "frac" for c in [*ours.values(), *paper.values()]}
    paths = write_table(df, out_dir, "fusion", "RGB-D early fusion (paper B Table V)", notes, force=force,
                        formats=formats)
    return _finish(paths, [g[0] for g in groups], out_dir, "fusion", labels, force)
