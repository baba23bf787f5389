"""Gesture tables from gesture runs' metrics files, paper B's rows beside ours:

- ``gestures``: Table VI (accuracy %, frames/s of RGB-EfficientNet, Depth-EfficientNet and
  HandClasNet), one row per setting or per leave-one-subject-out group of settings,
- ``gestures_sota``: Table VII (published fingerspelling5 accuracies) beside our HandClasNet rows,
- ``gestures_per_class``: per-class accuracy (%) and test support of each setting,
- ``gestures_confusion_<run>.png``: each run's confusion matrix,
- ``gestures_teleop``: from teleop runs of the gestures scenario (semantic mapping), the measured
  analogue of paper B Table VIII's row "Number of hand gestures 7": per Table II gesture the
  gesture accuracy and the commanded / achieved posture errors of each setting, a pooled row, the
  paper's row.

Seeds (:mod:`handkit.reports.seeds`): runs equal in every recorded setting but the seed are one
setting (a *fold*); its numbers are :class:`~handkit.reports.seeds.Stat` cells (mean ± std over the
seeds, each run's value in the CSV), formatted per kind (:mod:`handkit.reports.formats`) only when
written. Folds holding out different subjects are not seeds: a leave-one-subject-out row's value
per seed is the mean over its folds, and its spread is over the seeds.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from handkit.plots import plot_confusion
from handkit.reports.formats import format_number
from handkit.reports.paper_numbers import (
    GESTURE_PAPER_SETUP,
    GESTURE_PER_CLASS_B,
    GESTURE_SOTA_B7,
    GESTURE_TABLE_B6,
    TELEOP_GESTURES_B8,
)
from handkit.reports.seeds import (
    RULE,
    SEEDS_COL,
    Stat,
    group_runs,
    run_seed,
    run_settings,
    seeds_label,
    spread_columns,
    versus_baseline,
)
from handkit.reports.tables import (
    PROTOCOL_DISPLAY_KEYS,
    ordering_note,
    protocol_note,
    run_problem,
    run_where,
    skipped_note,
    warn_skipped,
    write_table,
)
from handkit.teleop.mapping import PAPER_B_POSTURES

#: the model's streams (``summary.model.streams``) -> paper B Table VI row it reproduces
MODEL_ROWS: dict[frozenset[str], str] = {
    frozenset({"rgb"}): "RGB-EfficientNet",
    frozenset({"depth"}): "Depth-EfficientNet",
    frozenset({"rgb", "depth"}): "HandClasNet",
}
#: what ``curves[stage]`` of a gesture run must hold
CURVE_KEYS = ("classes", "per_class_accuracy", "support", "confusion")
#: summary keys that are results, not settings (never compared when grouping runs)
_RESULT_KEYS = ("global_step", "fit_seconds", "parameters")
#: data settings that change no number (``root`` is the record's ``dataset``)
_LOADER_KEYS = ("root", "num_workers", "cache_images")
#: the config.yaml setting naming a fold's held-out subjects (not compared between the folds of a row)
_CONFIG_TEST_SUBJECTS = "config.data.subject_split.test"
PAPER_SOURCE = "paper B Table VI"

#: one setting: its runs over seeds, ordered by seed (:func:`handkit.reports.seeds.group_runs`)
Fold = list[dict[str, Any]]
#: one of our rows: its folds (one, or one per held-out subject of a leave-one-subject-out row)
Row = list[Fold]


def _data(rec: dict[str, Any]) -> dict[str, Any]:
    return rec["summary"].get("data") or {}


def _model(rec: dict[str, Any]) -> dict[str, Any]:
    return rec["summary"].get("model") or {}


def _model_label(rec: dict[str, Any]) -> str:
    streams = _model(rec).get("streams") or []
    return MODEL_ROWS.get(frozenset(streams), "+".join(streams) + " classifier")


def _test_subjects(rec: dict[str, Any]) -> list[str] | None:
    """The held-out test subjects of a run split by subject (None: the dataset's split column)."""
    split = _data(rec).get("subject_split")
    return [str(s) for s in split.get("test") or []] if isinstance(split, dict) else None


def _usable(rec: dict[str, Any], stage: str) -> str | None:
    """Why a gesture run cannot be a row (None when it can)."""
    if rec["metrics"][stage].get("accuracy") is None:
        return f"no {stage} accuracy in its metrics"
    curves = (rec.get("curves") or {}).get(stage)
    if not isinstance(curves, dict) or any(curves.get(k) is None for k in CURVE_KEYS):
        return f"no {stage} curves ({', '.join(CURVE_KEYS)})"
    if not _model(rec).get("streams"):
        return "summary.model.streams not recorded"
    return None


def _settings(rec: dict[str, Any]) -> str:
    """Everything recorded about how a run was trained and scored except its results and its held-out
    test subjects (dataset, protocol, experiment, model, data, loss, epochs), as JSON."""
    summary = {k: v for k, v in rec["summary"].items() if k not in _RESULT_KEYS}
    data = {k: v for k, v in _data(rec).items() if k not in _LOADER_KEYS}
    if isinstance(data.get("subject_split"), dict):
        data["subject_split"] = {k: v for k, v in data["subject_split"].items() if k != "test"}
    summary["data"] = data
    protocol = {k: v for k, v in rec["protocol"].items() if k not in PROTOCOL_DISPLAY_KEYS}
    key = {"experiment": rec["experiment"], "dataset": Path(str(rec["dataset"])).as_posix(), "protocol": protocol,
           "summary": summary}
    return json.dumps(key, sort_keys=True, default=str)


def _fold_key(fold: Fold) -> str:
    """What the folds of one leave-one-subject-out row share: :func:`_settings`, the ``config.yaml``
    settings (:func:`handkit.reports.seeds.run_settings`) but the held-out subjects, and the seeds run."""
    config = {k: v for k, v in run_settings(fold[0]).items()
              if k.startswith("config.") and k != _CONFIG_TEST_SUBJECTS}
    return json.dumps([_settings(fold[0]), config, [run_seed(r) for r in fold]], sort_keys=True)


def _held_out(row: Row) -> list[str]:
    """The held-out subject of each fold of a leave-one-subject-out row."""
    return [_test_subjects(f[0])[0] for f in row]


def _is_loso(row: Row) -> bool:
    return len(_test_subjects(row[0][0]) or []) == 1


def _row_groups(folds: list[Fold]) -> list[Row]:
    """Our rows: each fold alone, except folds holding out one subject each that agree in every other
    setting and ran the same seeds (:func:`_fold_key`): those form leave-one-subject-out rows (a
    held-out subject met twice starts another row)."""
    rows: list[Row] = []
    sets: dict[str, list[Row]] = {}
    for fold in folds:
        subjects = _test_subjects(fold[0])
        if subjects is None or len(subjects) != 1:
            rows.append([fold])
            continue
        candidates = sets.setdefault(_fold_key(fold), [])
        row = next((r for r in candidates if subjects[0] not in _held_out(r)), None)
        if row is None:
            row = []
            candidates.append(row)
            rows.append(row)
        row.append(fold)
    return rows


def _run_ids(runs: list[dict[str, Any]]) -> list[str]:
    """Short unique run names: each run folder relative to the folder common to all of them."""
    dirs = [Path(r["run_dir"]).resolve() for r in runs]
    common = Path(os.path.commonpath(dirs)) if len(dirs) > 1 else dirs[0].parent
    return [d.name if d == common else d.relative_to(common).as_posix() for d in dirs]


def _file_names(ids: list[str]) -> list[str]:
    """File-name-safe, unique forms of ``ids``."""
    names: list[str] = []
    for rid in ids:
        base = name = re.sub(r"[^A-Za-z0-9._-]+", "_", rid).strip("_") or "run"
        n = 2
        while name in names:
            name, n = f"{base}_{n}", n + 1
        names.append(name)
    return names


def _finite(values: Iterable[Any]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def _mean(values: Iterable[Any]) -> float | None:
    """Mean of the finite values (None when there is none)."""
    vals = _finite(values)
    return sum(vals) / len(vals) if vals else None


def _over_seeds(row: Row, get: Callable[[dict[str, Any]], Any], scale: float = 1.0) -> Stat | None:
    """``scale * get(run)`` of the row per seed (with several folds: the mean over its folds of that
    seed's runs) as a :class:`Stat`; None when no run has the number."""
    values = []
    for j in range(len(row[0])):
        v = _mean(get(f[j]) for f in row)
        values.append(None if v is None else scale * v)
    cell = Stat(tuple(values), tuple(run_seed(r) for r in row[0]))
    return cell if cell.n else None


def _metric(stage: str, name: str) -> Callable[[dict[str, Any]], Any]:
    return lambda r: r["metrics"][stage].get(name)


def _pct(v: float | None) -> str | None:
    """A fraction as a percentage with 1 decimal (notes text)."""
    return None if v is None or not math.isfinite(float(v)) else format_number(100 * float(v), "pct")


def _span(values: list[Any]) -> str | None:
    """``"400"`` or ``"380-420"`` of integers (None when none is recorded)."""
    vals = sorted({int(v) for v in values if v is not None})
    if not vals:
        return None
    return str(vals[0]) if len(vals) == 1 else f"{vals[0]}-{vals[-1]}"


def _data_label(rec: dict[str, Any]) -> str:
    return Path(str(rec["dataset"])).name + (" (synthetic)" if _data(rec).get("synth") else "")


def _classes_label(rec: dict[str, Any]) -> str:
    name = rec["protocol"].get("classes") or _data(rec).get("classes")
    count = _model(rec).get("num_classes")
    return f"{name} ({count} classes)" if count else str(name)


def _input_label(rec: dict[str, Any]) -> str:
    size = _model(rec).get("input_size")
    return f"{size}x{size}"


def _split_label(folds: list[dict[str, Any]]) -> str:
    """How a row was split into training and test data (``folds``: one run of each of its folds)."""
    subjects = _test_subjects(folds[0])
    if subjects is None:
        return "the dataset's split column"
    val = (_data(folds[0]).get("subject_split") or {}).get("val")
    tail = f"; val subjects {', '.join(map(str, val))}" if val else ""
    if len(subjects) != 1:
        return f"test subjects {', '.join(subjects)}{tail}"
    if len(folds) == 1:
        return f"held-out subject {subjects[0]}{tail}"
    held = ", ".join(_test_subjects(r)[0] for r in folds)
    return f"leave-one-subject-out, {len(folds)} folds ({held}){tail}"


def _row_split(row: Row) -> str:
    return _split_label([f[0] for f in row])


def _threads(runs: list[dict[str, Any]]) -> list[int]:
    return sorted({int(s["threads"]) for r in runs if (s := r.get("speed") or {}).get("threads") is not None})


def _protocol_key(rec: dict[str, Any]) -> str:
    return json.dumps({k: v for k, v in rec["protocol"].items() if k not in PROTOCOL_DISPLAY_KEYS}, sort_keys=True)


def _protocol_notes(runs: list[dict[str, Any]]) -> list[str]:
    """One protocol line when every run shares the protocol, else the runs under each one."""
    holders: dict[str, list[str]] = {}
    for r in runs:
        holders.setdefault(_protocol_key(r), []).append(f"`{r['run_dir']}`")
    if len(holders) == 1:
        return [protocol_note(runs)]
    return ["protocols differ between rows (record[\"protocol\"] without its label): "
            + "; ".join(f"`{k}` in {', '.join(dirs)}" for k, dirs in holders.items())
            + "; rows under different protocols are never averaged and do not compare."]


def _extremes(classes: list[str], accuracy: list[Stat | None]) -> str:
    """``highest 100.0 % (Y), lowest 41.9 % (1)`` of per-class accuracies (%, means over seeds)."""
    vals = {c: round(a.mean, 1) for c, a in zip(classes, accuracy) if a is not None}
    if not vals:
        return "no class with a test sample"
    hi, lo = max(vals.values()), min(vals.values())
    return (f"highest {hi:.1f} % ({', '.join(c for c, v in vals.items() if v == hi)}), "
            f"lowest {lo:.1f} % ({', '.join(c for c, v in vals.items() if v == lo)})")


def _listing(values: Iterable[Any]) -> str:
    return ", ".join(sorted({str(v) for v in values}))


def _baselines(rows: list[Row]) -> list[int]:
    """Per row, the index of its baseline row: the first row on the same data, class set, split and protocol."""
    keys = [json.dumps([_data_label(r[0][0]), _classes_label(r[0][0]), _row_split(r), _protocol_key(r[0][0])])
            for r in rows]
    return [keys.index(k) for k in keys]


def _table_b6(rows_ours: list[Row], stage: str) -> tuple[pd.DataFrame, list[str], dict[str, str]]:
    """Table VI: the paper's rows, then one row of ours per setting; the notes saying what differs;
    the columns' number formats."""
    setup = GESTURE_PAPER_SETUP
    paper_acc, paper_fps = "paper: accuracy %", f"paper: frames/s ({setup['device']})"
    ours_acc, ours_f1 = f"ours: accuracy % ({stage} split)", f"ours: macro F1 % ({stage} split)"
    stream_acc = {s: f"ours: {name} stream of the fused model, accuracy %" for s, name in (("rgb", "RGB"),
                                                                                           ("depth", "depth"))}
    ours_fps = "ours: frames/s (batch 1, eager PyTorch)"
    subjects = sorted({s for row in rows_ours if _is_loso(row) for s in _held_out(row)})
    held = {s: f"ours: accuracy % ({stage} split), held-out subject {s}" for s in subjects}
    rows: list[dict[str, Any]] = [
        {"source": PAPER_SOURCE, "model": name, "data": setup["data"], "classes": setup["classes"],
         "split": setup["split"], "backbone": setup["backbone"], "input size": setup["input_size"],
         paper_acc: acc, paper_fps: fps, "timed on": setup["device"]}
        for name, (acc, fps) in GESTURE_TABLE_B6.items()]
    mine = []
    for row in rows_ours:
        first, row_runs = row[0][0], [r for f in row for r in f]
        threads = _threads(row_runs)
        mine.append({
            "source": "ours", "model": _model_label(first), "experiment": first["experiment"],
            "data": _data_label(first), "classes": _classes_label(first), "split": _row_split(row),
            "folds": len(row) if _is_loso(row) else None, "backbone": _model(first).get("backbone"),
            "input size": _input_label(first), ours_acc: _over_seeds(row, _metric(stage, "accuracy"), 100),
            ours_f1: _over_seeds(row, _metric(stage, "macro_f1"), 100),
            **{col: _over_seeds(row, _metric(stage, f"accuracy_{s}"), 100) for s, col in stream_acc.items()},
            **({held[s]: _over_seeds([f], _metric(stage, "accuracy"), 100) for s, f in zip(_held_out(row), row)}
               if _is_loso(row) else {}),
            ours_fps: _over_seeds(row, lambda r: (r.get("speed") or {}).get("fps_batch1")),
            "timed on": f"CPU, {'/'.join(map(str, threads))} thread(s)" if threads else "not timed",
            "steps": _span([r["summary"].get("global_step") for r in row_runs]),
        })
    baselines, vs = _baselines(rows_ours), "vs baseline: accuracy %"
    cells, seed_lines = spread_columns([row[0] for row in rows_ours], [m[ours_acc] for m in mine], baselines,
                                       "accuracy %", places=1)
    for col, values in cells.items():
        for m, v in zip(mine, values):
            m[col] = v
    columns = ["source", "model", "experiment", "data", "classes", "split", "folds", *([SEEDS_COL] if cells else []),
               "backbone", "input size", paper_acc, paper_fps, ours_acc, *([vs] if cells else []), ours_f1,
               *stream_acc.values(), *held.values(), ours_fps, "timed on", "steps"]
    runs = [r for row in rows_ours for f in row for r in f]
    threads = _threads(runs)
    notes = [
        (f"paper ({PAPER_SOURCE}): {setup['data']} ({setup['classes']}), {setup['split']}, {setup['backbone']} "
         f"streams at {setup['input_size']}, frames/s on {setup['device']} (GPUs). ours: data "
         f"{_listing(_data_label(r) for r in runs)}, class set(s) {_listing(_classes_label(r) for r in runs)}, "
         f"backbone(s) {_listing(_model(r).get('backbone') for r in runs)}, input "
         f"{_listing(_input_label(r) for r in runs)}, {stage} split as the row's split column says. Compare the "
         "ordering of the rows, not absolute values, unless data, class set and preset match."),
        (f"ours frames/s: eager PyTorch, batch 1, the classifier only (no crop step), on "
         f"{'/'.join(map(str, threads)) or '?'} CPU thread(s) of the machine that trained the run (the record "
         "holds the thread count, not the device); the paper's are on GPUs: the two frames/s columns do not compare."),
        (f"accuracy: top-1 over the {stage} samples of the fused output (torchmetrics); macro F1: unweighted mean of "
         "the classes' F1; 'RGB / depth stream of the fused model': each stream of that one two-stream HandClasNet "
         "scored alone, not a separate single-stream run (those are the RGB- / Depth-EfficientNet rows)."),
        ("leave-one-subject-out rows: runs holding out one subject each whose every other recorded setting (dataset, "
         "protocol, class set, experiment, model, backbone, input size, data and loss settings, config.yaml) is "
         "equal and that ran the same seeds; accuracy, macro F1 and frames/s are the means over the folds (per seed, "
         "when there are several: folds are held-out subjects, not seeds, and the spread and the test are over the "
         "seeds' fold means), the 'held-out subject' columns each fold's accuracy (over its seeds). Runs differing "
         "in any setting are separate rows and are never averaged."),
        *_protocol_notes(runs),
        *seed_lines,
    ]
    if cells:
        notes.append(f"baseline rows of `{vs}` (each row is tested against the first of our rows "
                     "on the same data, class set, split and protocol, in the order RGB-EfficientNet, "
                     "Depth-EfficientNet, HandClasNet; the difference in percentage points): "
                     + "; ".join(f"{mine[b]['model']} on {mine[b]['data']}, {mine[b]['classes']}, {mine[b]['split']}"
                                 for b in dict.fromkeys(baselines)) + ".")
    for data, classes in dict.fromkeys((m["data"], m["classes"]) for m in mine):
        same = [m for m in mine if (m["data"], m["classes"]) == (data, classes)]
        notes.append(ordering_note(f"our {stage} accuracy on {data}, {classes}, vs the paper's Table VI accuracy",
                                   [(m["model"], m[ours_acc].mean, GESTURE_TABLE_B6.get(m["model"], (None,))[0])
                                    for m in same]))
    notes += [f"folds of the {m['model']} row '{m['split']}' on {m['data']}: "
              + ", ".join(f"{s} " + ", ".join(f"`{r['run_dir']}`" for r in f) for s, f in zip(_held_out(row), row))
              for row, m in zip(rows_ours, mine) if len(row) > 1]
    formats = {paper_acc: "pct", paper_fps: "int", ours_acc: "pct", ours_f1: "pct",
               **dict.fromkeys([*stream_acc.values(), *held.values()], "pct"), ours_fps: "fps", "folds": "int"}
    df = pd.DataFrame(rows + mine, columns=columns).astype({"folds": "Int64"})
    return df, notes, formats


def _table_b7(rows_ours: list[Row], stage: str) -> tuple[pd.DataFrame, list[str], dict[str, str]]:
    """Table VII: the paper's rows, then our two-stream (HandClasNet) rows; the notes; the number formats."""
    setup = GESTURE_PAPER_SETUP
    paper, ours = f"paper B Table VII: average accuracy % ({setup['data']})", f"ours: accuracy % ({stage} split)"
    rows: list[dict[str, Any]] = [{"method": name, "source": "paper B Table VII", "data": setup["data"], paper: acc}
                                  for name, acc in GESTURE_SOTA_B7.items()]
    fused = [row for row in rows_ours if _model_label(row[0][0]) == "HandClasNet"]
    seeds = any(len(row[0]) > 1 for row in fused)
    rows += [{"method": "HandClasNet", "source": "ours", "data": _data_label(row[0][0]),
              "classes": _classes_label(row[0][0]), "split": _row_split(row),
              "backbone": _model(row[0][0]).get("backbone"), "input size": _input_label(row[0][0]),
              ours: _over_seeds(row, _metric(stage, "accuracy"), 100),
              **({SEEDS_COL: seeds_label(row[0])} if seeds else {})} for row in fused]
    notes = [
        (f"paper: average accuracy on {setup['data']} ({setup['classes']}) as paper B Table VII reports it for each "
         "method; ours: our two-stream HandClasNet rows of gestures.md (the split column says how each was tested; "
         "leave-one-subject-out rows give the mean over the folds), under the protocol below."),
        *_protocol_notes([r for row in (fused or rows_ours) for f in row for r in f]),
        *([] if fused else ["no two-stream (HandClasNet) run among the given runs: only the paper's rows."]),
        *([(f"seeds: our rows are mean ± sample standard deviation over the seeds in `{SEEDS_COL}` (each run's "
            "value in the CSV's `... per seed` column); gestures.md tests them against its baseline rows.")]
          if seeds else []),
    ]
    columns = ["method", "source", "data", "classes", "split", *([SEEDS_COL] if seeds else []), "backbone",
               "input size", paper, ours]
    return pd.DataFrame(rows, columns=columns), notes, {paper: "pct", ours: "pct"}


def _fold_name(fold: Fold, ids: dict[str, str]) -> str:
    """``fused``; over seeds ``fused_s0 and 2 more seed(s)``."""
    return ids[fold[0]["run_dir"]] + (f" and {len(fold) - 1} more seed(s)" if len(fold) > 1 else "")


def _class_values(rec: dict[str, Any], stage: str, key: str) -> dict[str, Any]:
    """``{class label: curves[stage][key] of that class}`` of a run (key: per_class_accuracy, support)."""
    c = rec["curves"][stage]
    return dict(zip(map(str, c["classes"]), c[key]))


def _support(fold: Fold, stage: str, label: str) -> int | Stat | None:
    """Test samples of class ``label``: the count when the fold's runs agree, else a :class:`Stat` over them."""
    counts = [_class_values(r, stage, "support").get(label) for r in fold]
    if all(c is None for c in counts):
        return None
    if len(set(counts)) == 1:
        return int(counts[0])
    return Stat(tuple(None if c is None else float(c) for c in counts), tuple(run_seed(r) for r in fold))


def _per_class_table(folds: list[Fold], stage: str, ids: dict[str, str],
                     ) -> tuple[pd.DataFrame, list[str], dict[str, str]]:
    """Per-class accuracy % and support: one row per class label, two columns per setting (mean ± std
    over its seeds); the notes; the number formats."""
    classes = list(dict.fromkeys(str(c) for f in folds for r in f for c in r["curves"][stage]["classes"]))
    table: dict[str, list[Any]] = {"class": classes}
    formats: dict[str, str] = {}
    extremes = []
    for fold in folds:
        name, model = _fold_name(fold, ids), _model_label(fold[0])
        acc = [_over_seeds([fold], lambda r, k=k: _class_values(r, stage, "per_class_accuracy").get(k), 100)
               for k in classes]
        acc_col, support_col = f"{name} ({model}): accuracy %", f"{name} ({model}): support"
        table[acc_col] = acc
        table[support_col] = [_support(fold, stage, k) for k in classes]
        formats |= {acc_col: "pct", support_col: "int"}
        own = [str(c) for c in fold[0]["curves"][stage]["classes"]]
        extremes.append(f"ours {name} ({model}, {_classes_label(fold[0])}): "
                        f"{_extremes(own, [acc[classes.index(k)] for k in own])}")
    hi, lo = GESTURE_PER_CLASS_B["highest"], GESTURE_PER_CLASS_B["lowest"]
    notes = [
        (f"ours: per-class accuracy (recall of the class, %) and support (samples) on the {stage} split; an empty "
         "accuracy with support 0: no sample of that class; both empty: the class is not in that run's class set."),
        (f"paper B: HandClasNet on {GESTURE_PAPER_SETUP['data']}: highest {hi[0]:.0f} % ({', '.join(hi[1])}), "
         f"lowest {lo[0]:.0f} % ({', '.join(lo[1])})."),
        *extremes,
    ]
    if any(len(f) > 1 for f in folds):
        notes.append("seeds: a setting run with several seeds is one pair of columns ('and N more seed(s)'): "
                     "mean ± sample standard deviation over its seeds (each run's value in the CSV's `... per seed` "
                     "columns); the highest / lowest classes are of the means.")
    return pd.DataFrame(table, dtype=object), notes, formats



#: the teleop scenario whose runs ``gestures_teleop`` tabulates (other teleop runs: ``handkit-report teleop``)
TELEOP_SCENARIO = "gestures"
TELEOP_PAPER_SOURCE = "paper B Table VIII"
#: a teleop run's per-gesture scores: ``gesture/<g>/<name>``, a repeated segment ``gesture/<g>@<frame>/<name>``
_GESTURE_KEY = re.compile(r"^gesture/(?P<g>[^/]+?)(?:@\d+)?/(?P<name>accuracy|posture_cmd_err_rad|posture_err_rad)$")
#: what each pilot of the gestures scenario is
_PILOTS = {
    "scripted": "scripted: the true gestures (each hand record carries the gesture shown; nothing classified)",
    "closed_loop": "closed loop: the gesture pilot rendered as RGB-D frames, each hand's gesture classified by",
}


def _is_teleop(rec: dict[str, Any]) -> bool:
    return rec.get("kind") == "teleop" or rec.get("task") == "teleop"


def _teleop_problem(rec: dict[str, Any]) -> str | None:
    """Why a teleop run cannot be a ``gestures_teleop`` column (None when it can)."""
    m = rec.get("metrics")
    if not isinstance(m, dict):
        return "the record has no 'metrics' object"
    scenario = rec.get("scenario")
    if scenario != TELEOP_SCENARIO and m.get("gesture_accuracy") is None:
        return (f"teleop run of scenario {scenario!r}, not the {TELEOP_SCENARIO} scenario "
                "(handkit-report teleop tabulates it)")
    mode = (rec.get("mapping") or {}).get("mode")
    if mode != "semantic":
        return f"teleop run of the gestures scenario with mapping.mode {mode!r}, not 'semantic'"
    if m.get("gesture_accuracy") is None:
        return "no gesture scores (gesture_accuracy) in its metrics"
    return None


def _classifier_run(rec: dict[str, Any]) -> str | None:
    """The classifier's run folder name (``runs/cls/checkpoints/last.ckpt`` -> ``cls``), None without one."""
    network = rec.get("perception_network")
    if not network:
        return None
    path = Path(str(network))
    folder = path.parent.parent if path.parent.name == "checkpoints" else path.parent
    return folder.name or path.name


def _teleop_labels(runs: list[dict[str, Any]]) -> list[str]:
    """Column labels: the pilot and the classifier's run folder; the run folder added where two would match."""
    labels = [str(r.get("pilot")) + (f" ({c})" if (c := _classifier_run(r)) else "") for r in runs]
    ids = _run_ids(runs)
    return [f"{lab} [{rid}]" if labels.count(lab) > 1 else lab for lab, rid in zip(labels, ids)]


def _gesture_scores(rec: dict[str, Any]) -> dict[str, dict[str, list[float]]]:
    """``{gesture: {name: [value per segment]}}`` from a teleop run's ``gesture/...`` metrics."""
    out: dict[str, dict[str, list[float]]] = {}
    for key, value in rec["metrics"].items():
        if (match := _GESTURE_KEY.match(key)) and value is not None:
            out.setdefault(match["g"], {}).setdefault(match["name"], []).append(float(value))
    return out


def _scenario_settings(rec: dict[str, Any]) -> tuple[dict[str, Any], str | None]:
    """The run's scenario settings (segment_s, settle_s, gestures) and where they were read: the record
    when it holds them, else ``config.yaml`` beside ``metrics.json``; ``({}, None)`` when neither does."""
    if isinstance(rec.get("scenario"), dict):
        return rec["scenario"], "the record"
    path = Path(str(rec.get("run_dir", "."))) / "config.yaml"
    try:
        config = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return {}, None
    scenario = config.get("scenario") if isinstance(config, dict) else None
    if not isinstance(scenario, dict) or scenario.get("name", rec.get("scenario")) != rec.get("scenario"):
        return {}, None
    return scenario, "config.yaml"


def _seconds(settings: dict[str, Any], key: str) -> str:
    value = settings.get(key)
    return f"{float(value):g} s" if isinstance(value, (int, float)) else "unknown"


def _teleop_note(rec: dict[str, Any], label: str) -> str:
    """One run's notes line: pilot, robot, scenario settings, perception and unknown-gesture counts, tracking."""
    m = rec["metrics"]
    pilot = str(rec.get("pilot"))
    what = _PILOTS.get(pilot, f"{pilot} (not a pilot the gestures scenario knows)")
    if pilot == "closed_loop":
        what += f" HandClasNet `{rec.get('perception_network') or 'not recorded'}`"
        if m.get("perception/gesture_accuracy") is not None:
            what += f" (its accuracy over the hand frames {_pct(m['perception/gesture_accuracy'])} %"
            if m.get("perception/gesture_prob_mean") is not None:
                what += f", mean class probability {float(m['perception/gesture_prob_mean']):.3f}"
            if m.get("perception/hands_missed") is not None:
                what += f", hands missed {float(m['perception/hands_missed']):.0f}"
            what += ")"
    settings, source = _scenario_settings(rec)
    where = (f"from {source}" if source else
             "unknown: not in the record and no config.yaml beside its metrics.json")
    shown = settings.get("gestures")
    order = f", gestures shown {' '.join(map(str, shown))}" if isinstance(shown, list) else ""
    arms = (rec.get("mapping") or {}).get("arms") or []
    unknown = m.get("counts/mapping_gesture_unknown")
    segments = m.get("gesture_segments")
    parts = [
        f"{label} (`{rec['run_dir']}`): pilot {what}",
        f"robot {rec.get('robot') or 'not recorded'}" + (f" (arms {', '.join(map(str, arms))})" if arms else ""),
        (f"segment length {_seconds(settings, 'segment_s')} per gesture, settle time {_seconds(settings, 'settle_s')}"
         f" ({where}){order}"),
        f"{'unknown' if segments is None else f'{float(segments):.0f}'} segment(s)",
        ("unknown-gesture frames (counts/mapping_gesture_unknown): "
         + ("not recorded" if unknown is None else f"{float(unknown):.0f}")),
    ]
    track, e2e = m.get("track_mean_mm"), m.get("e2e_mean_mm")
    if track is not None or e2e is not None:
        parts.append("hands held still, so the arm should not move: TCP vs command mean "
                     + ("not recorded" if track is None else f"{float(track):.2f} mm")
                     + ", TCP vs pilot path mean " + ("not recorded" if e2e is None else f"{float(e2e):.2f} mm"))
    return "; ".join(parts) + "."


def _gesture_score(rec: dict[str, Any], gesture: str, name: str) -> float | None:
    """A teleop run's mean ``name`` over the segments of ``gesture`` (None when it shows no such segment)."""
    return _mean(_gesture_scores(rec).get(gesture, {}).get(name, []))


def _teleop_seed_note(groups: list[Fold], labels: list[str], accuracy: list[Stat | None]) -> str:
    """The seeds line of ``gestures_teleop``: with repeated runs each column's runs and its pooled gesture
    accuracy tested against the first column's (:data:`handkit.reports.seeds.RULE`)."""
    if all(len(g) == 1 for g in groups):
        return ("one run per column (n=1): no seed spread is shown and no column is tested against another; repeat "
                "the runs with seed=0,1,2 (handkit-teleop -m ... seed=0,1,2) for mean ± std over seeds.")
    empty = Stat((), ())
    tests = "; ".join(f"{lab}: {seeds_label(g)}, "
                      + versus_baseline(acc or empty, accuracy[0], i == 0, higher_is_better=True, places=1)
                      for i, (g, lab, acc) in enumerate(zip(groups, labels, accuracy)))
    return (f"seeds: teleop runs equal in every recorded setting but the seed (metrics record without results + "
            f"config.yaml without seed and output paths) form one column: its numbers are mean ± sample standard "
            f"deviation over the runs (each run's value in the CSV's `... per seed` columns). Per column, its runs and "
            f"its pooled gesture accuracy % against the first column's ({labels[0]}, the baseline; difference in "
            f"percentage points): {tests}. {RULE}.")


def _teleop_table(groups: list[Fold]) -> tuple[pd.DataFrame, list[str], dict[str, str]]:
    """``gestures_teleop``: one row per gesture (Table II's first, in its order), the pooled row and the
    paper's row; three columns per setting (its runs over seeds: mean ± std); the notes; the number formats."""
    runs = [r for g in groups for r in g]
    labels = _teleop_labels([g[0] for g in groups])
    shown = {g for r in runs for g in _gesture_scores(r)}
    gestures = [*PAPER_B_POSTURES, *sorted(shown - set(PAPER_B_POSTURES))]
    meanings = {g: p.meaning for g, p in PAPER_B_POSTURES.items()}
    for r in runs:
        for g, posture in ((r.get("mapping") or {}).get("postures") or {}).items():
            meanings.setdefault(str(g), (posture or {}).get("meaning"))
    acc_col = {lab: f"{lab}: gesture accuracy %" for lab in labels}
    cmd_col = {lab: f"{lab}: commanded posture error rad" for lab in labels}
    act_col = {lab: f"{lab}: achieved posture error rad" for lab in labels}
    paper = {"map": "paper: detection mAP %", "track": "paper: mean tracking error mm", "delay": "paper: delay s"}
    rows: list[dict[str, Any]] = []
    for gesture in gestures:
        row: dict[str, Any] = {"source": "ours", "gesture": gesture, "meaning": meanings.get(gesture)}
        for lab, group in zip(labels, groups):
            for col, name, scale in ((acc_col, "accuracy", 100), (cmd_col, "posture_cmd_err_rad", 1),
                                     (act_col, "posture_err_rad", 1)):
                row[col[lab]] = _over_seeds([group], lambda r, n=name, g=gesture: _gesture_score(r, g, n), scale)
        rows.append(row)
    segments = _span([r["metrics"].get("gesture_segments") for r in runs])
    pooled: dict[str, Any] = {"source": "ours", "gesture": "pooled", "meaning": f"all segments ({segments or '?'} per run)"}
    for lab, group in zip(labels, groups):
        for col, name, scale in ((acc_col, "gesture_accuracy", 100), (cmd_col, "posture_cmd_err_rad", 1),
                                 (act_col, "posture_err_rad", 1)):
            pooled[col[lab]] = _over_seeds([group], lambda r, n=name: r["metrics"].get(n), scale)
    rows.append(pooled)
    b8 = TELEOP_GESTURES_B8
    rows.append({"source": TELEOP_PAPER_SOURCE, "gesture": f"{b8['gestures']:.0f} gestures", "meaning": "Table II",
                 paper["map"]: b8["detection_map_pct"], paper["track"]: b8["track_mean_mm"],
                 paper["delay"]: b8["latency_ms"] / 1000})
    columns = ["source", "gesture", "meaning",
               *(c for lab in labels for c in (acc_col[lab], cmd_col[lab], act_col[lab])), *paper.values()]
    repeated = sorted({g for r in runs for g, v in _gesture_scores(r).items() if len(v.get("accuracy", [])) > 1})
    notes = [
        (f"paper ({TELEOP_PAPER_SOURCE}, row \"Number of hand gestures {b8['gestures']:.0f}\"): the paper's real "
         f"system run with the {b8['gestures']:.0f} Table II gestures: detection mAP {b8['detection_map_pct']:.1f} %, "
         f"mean tracking error {b8['track_mean_mm']:.1f} mm, delay {b8['latency_ms'] / 1000:.2f} s. The paper gives "
         "no per-gesture (nor pooled) gesture accuracy in teleoperation, and no posture error: our accuracy and "
         "posture columns have no paper counterpart; its tracking error and delay are of its real robot end to end, "
         "ours (below) are simulated with the hands held still and do not compare."),
        ("ours: gesture accuracy %: the fraction of the segment's true hands (one per mapped arm and control frame) "
         "whose record carries the gesture shown (a missing record counts as wrong); commanded posture error: mean "
         "|command - stored posture| (rad) over the 12 finger joints of each mapped hand, over the physics steps from "
         "the settle time after the segment's start to its end (0 when the gesture was recognised and the command "
         "had switched); achieved posture error: the same for the simulated finger angles (recognition plus the "
         "hand servo). The pooled row: over all segments of the run (its gesture_accuracy, posture_cmd_err_rad, "
         "posture_err_rad)."),
        (f"gestures and meanings: paper B Table II ({', '.join(f'{g} {p.meaning}' for g, p in PAPER_B_POSTURES.items())}); "
         "the paper shows the postures only as photos, so the stored commands are the project's choices "
         "(handkit.teleop.mapping.PAPER_B_POSTURES, recorded in each run's mapping.postures)."),
        ("unknown-gesture frames (counts/mapping_gesture_unknown): frames whose recognised gesture has no stored "
         "posture; there the arm keeps its last hand command. Non-zero means the classifier's class set is larger "
         "than Table II's 7 gestures (it can name a gesture the semantic mapping has no posture for); such frames "
         "count as wrong in the gesture accuracy."),
        *(_teleop_note(r, lab) for g, lab in zip(groups, labels) for r in g),
        _teleop_seed_note(groups, labels, [pooled[acc_col[lab]] for lab in labels]),
    ]
    if repeated:
        notes.append(f"gestures shown in more than one segment ({', '.join(repeated)}): their rows are the mean over "
                     "those segments.")
    for g, lab in zip(groups, labels):
        stored = (g[0].get("mapping") or {}).get("postures") or {}
        differ = [k for k, p in PAPER_B_POSTURES.items() if k in stored
                  and [float(v) for v in (stored[k] or {}).get("hand") or []] != list(p.hand)]
        if differ:
            notes.append(f"{lab}: stored posture(s) of {', '.join(differ)} differ from handkit's Table II postures "
                         "(see its mapping.postures).")
    formats = {paper["map"]: "pct", paper["track"]: "mm", paper["delay"]: "s",
               **{acc_col[lab]: "pct" for lab in labels}, **{cmd_col[lab]: "rad" for lab in labels},
               **{act_col[lab]: "rad" for lab in labels}}
    return pd.DataFrame(rows, columns=columns), notes, formats


def _select(records: list[dict[str, Any]], stage: str) -> tuple[list[dict[str, Any]], list[dict[str, Any]],
                                                               list[tuple[str, str]]]:
    """The usable GestureTask runs, the usable teleop runs of the gestures scenario, and every skipped
    ``(file, reason)`` (starting with the files :func:`handkit.reports.tables.collect_runs` could not read),
    each skip warned about on stderr."""
    runs, teleop, skipped = [], [], list(getattr(records, "skipped", []))
    for i, rec in enumerate(records):
        if _is_teleop(rec):
            reason = _teleop_problem(rec)
        else:
            reason = run_problem(rec, "GestureTask", stage, ("experiment", "dataset", "protocol", "summary"))
            reason = reason or _usable(rec, stage)
        if reason is None:
            (teleop if _is_teleop(rec) else runs).append(rec)
            continue
        warn_skipped(run_where(rec, i), reason)
        skipped.append((run_where(rec, i), reason))
    return runs, teleop, skipped


def gesture_tables(records: list[dict[str, Any]], out_dir: Path, stage: str = "test", force: bool = False) -> list[Path]:
    """Paper B Tables VI-VII from the gesture runs, and the Table VIII gestures row from teleop runs of the
    gestures scenario (other tasks and scenarios, and runs without ``stage`` metrics or curves, are
    skipped; none left: ``ValueError``): ``gestures`` (accuracy %, macro F1 %, frames/s
    beside the paper's rows; runs equal but for the seed are one row, mean ± std over them, tested
    against the row's baseline; runs holding out one subject each in otherwise equal settings are one
    leave-one-subject-out row with the mean and each fold's accuracy), ``gestures_sota`` (Table VII
    beside our HandClasNet rows), ``gestures_per_class`` per setting and ``gestures_confusion_<run>.png``
    per run; ``gestures_teleop`` (per gesture, each teleop setting's gesture accuracy and posture errors
    beside the paper's row). Without a GestureTask run only ``gestures_teleop`` is written (its notes say so),
    without a teleop gestures run only the others. ``force``: overwrite report files no handkit tool wrote."""
    total = len(records) + len(getattr(records, "skipped", []))
    runs, teleop, skipped = _select(records, stage)
    if not runs and not teleop:
        raise ValueError(f"gestures: no usable GestureTask run among the {total} metrics file(s) given (nor a teleop "
                         f"run of the {TELEOP_SCENARIO} scenario): " + "; ".join(f"{f}: {r}" for f, r in skipped))
    runs = sorted(runs, key=lambda r: str(r["run_dir"]))
    teleop = sorted(teleop, key=lambda r: (r.get("pilot") != "scripted", str(r["run_dir"])))  # the truth first
    skipped_lines = skipped_note(skipped, total)
    paths: list[Path] = []
    if runs:
        paths += _classification_tables(runs, stage, out_dir, force, [
            *skipped_lines, "runs: " + ", ".join(f"`{r['run_dir']}`" for r in runs),
            *([f"teleop runs of the {TELEOP_SCENARIO} scenario: in gestures_teleop.md"] if teleop else [])])
    if teleop:
        df, notes, formats = _teleop_table(group_runs(teleop))
        if not runs:
            notes.append("no usable GestureTask run among the given runs: the classification tables (gestures, "
                         "gestures_sota, gestures_per_class: paper B Tables VI-VII) and the confusion matrices "
                         "were not written.")
        paths += write_table(df, out_dir, "gestures_teleop",
                             f"Teleoperation with the Table II gestures (paper B Table VIII, {TELEOP_SCENARIO} row)",
                             notes + skipped_lines + ["runs: " + ", ".join(f"`{r['run_dir']}`" for r in teleop)],
                             force=force, formats=formats)
    return paths


def _classification_tables(runs: list[dict[str, Any]], stage: str, out_dir: Path, force: bool,
                           tail: list[str]) -> list[Path]:
    """Tables VI-VII, the per-class table and the confusion PNGs of the usable GestureTask runs."""
    order = list(GESTURE_TABLE_B6)
    folds = group_runs(runs)
    rows = sorted(_row_groups(folds), key=lambda row: (order.index(_model_label(row[0][0]))
                                                       if _model_label(row[0][0]) in order else len(order),
                                                       _data_label(row[0][0]), _row_split(row)))
    ids = dict(zip((r["run_dir"] for r in runs), _run_ids(runs)))
    files = {d: f"gestures_confusion_{n}.png" for d, n in zip(ids, _file_names(list(ids.values())))}

    df, notes, formats = _table_b6(rows, stage)
    notes.append(f"confusion matrices ({stage} split; rows: true class, colour: fraction of the true class, cells: "
                 "counts): " + ", ".join(f"[{ids[d]}]({files[d]})" for d in ids))
    paths = write_table(df, out_dir, "gestures", "Gesture classification (paper B Table VI)", notes + tail,
                        force=force, formats=formats)
    df, notes, formats = _table_b7(rows, stage)
    paths += write_table(df, out_dir, "gestures_sota", "Comparison with published methods (paper B Table VII)",
                         notes + tail, force=force, formats=formats)
    df, notes, formats = _per_class_table(folds, stage, ids)
    paths += write_table(df, out_dir, "gestures_per_class", "Per-class gesture accuracy (paper B)", notes + tail,
                         force=force, formats=formats)
    for r in runs:
        c, d = r["curves"][stage], r["run_dir"]
        paths.append(plot_confusion(c["confusion"], [str(x) for x in c["classes"]], out_dir / files[d],
                                    f"{_model_label(r)} {ids[d]} ({stage} split)", force=force))
    return paths
