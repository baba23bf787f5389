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
from handkit.reports.tables import write_table

#: the figure :class:`handkit.tasks.detection.DetectionTask` writes into each run folder
EXAMPLES_FILE = "detections_test.png"


def _detection_records(records: list[dict[str, Any]], stage: str) -> list[dict[str, Any]]:
    """The detection runs, checked to hold ``stage`` and to share one evaluation protocol."""
    runs = [r for r in records if r.get("task") == "DetectionTask"]
    if not runs:
        raise ValueError("no detection runs (task DetectionTask) among the given metrics files")
    protocols = {r.get("protocol", {}).get("name") for r in runs}
    if len(protocols) > 1:
        raise ValueError(f"runs were scored by different protocols {sorted(map(str, protocols))}; report them separately")
    for r in runs:
        if stage not in r["metrics"]:
            raise ValueError(f"{r['run_dir']}: metrics file has no {stage!r} stage")
    return runs


#: registered detector name -> the papers' row name
MODEL_ROWS = {"centernet": "CenterNet", "handdetnet": "HandDetNet", "duhandlocnet": "DuHandLocNet"}


def _model_label(rec: dict[str, Any]) -> str:
    exp = rec.get("experiment") or ""
    name = rec.get("summary", {}).get("model", {}).get("name")
    base = DETECTOR_EXPERIMENTS.get(exp.removesuffix("_sides").removesuffix("_nobio"), MODEL_ROWS.get(name, exp))
    if exp.endswith("_sides"):
        base += " (2 classes L/R)"
    if exp.endswith("_nobio"):
        base += " (no L_b)"
    return base


def _data_label(rec: dict[str, Any]) -> str:
    return Path(rec.get("dataset", "")).name


def _notes(runs: list[dict[str, Any]], stage: str, paper: str) -> list[str]:
    protocol = runs[0].get("protocol", {})
    threads = sorted({int(r.get("speed", {}).get("threads", 0)) for r in runs if r.get("speed")})
    return [
        f"ours: {stage} split; protocol `{protocol.get('name')}` (COCO AP through torchmetrics + faster_coco_eval, "
        "side-agnostic 'hand' AP unless a column says left / right).",
        f"ours frames/s: eager PyTorch, batch 1, forward + max-pool decoding, on {threads or '?'} CPU thread(s) "
        "of the machine that trained the run; benchmarks/bench_detection_speed.py compares execution paths.",
        f"paper: {paper}; compare the ordering of rows, not absolute values, unless the data and preset match.",
        "runs: " + ", ".join(f"`{r['run_dir']}`" for r in runs),
    ]


def _examples_figure(runs: list[dict[str, Any]], out: Path, labels: list[str]) -> Path | None:
    """Stack the runs' test figures (one row each, with its label) into ``out``."""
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
    cv2.imwrite(str(out), np.vstack(rows))
    return out


def _finish(paths: list[Path], runs: list[dict[str, Any]], out_dir: Path, name: str, labels: list[str]) -> list[Path]:
    fig = _examples_figure(runs, out_dir / f"{name}_examples.png", labels)
    return paths + ([fig] if fig else [])


def detection_table(records: list[dict[str, Any]], out_dir: Path, stage: str = "test") -> list[Path]:
    """Paper A Table 1 / paper B Tables III-IV: the papers' detector rows (Egohands and Oxford AP,
    frames/s), then one row per run of ours (AP@[.50:.95], AP@.5, AP@.75, VOC AP@.5, frames/s)."""
    runs = _detection_records(records, stage)
    rows = [
        {"model": name, "source": "paper", "data": "Egohands / Oxford", "AP": EGOHANDS_AP.get(name),
         "AP (Oxford)": OXFORD_AP.get(name), "frames/s": EGOHANDS_FPS.get(name)}
        for name in DETECTOR_ROWS
    ]
    order = list(DETECTOR_EXPERIMENTS)
    runs = sorted(runs, key=lambda r: (order.index(r["experiment"]) if r["experiment"] in order else len(order), r["run_dir"]))
    labels = [_model_label(r) for r in runs]
    for rec, label in zip(runs, labels):
        m = rec["metrics"][stage]
        rows.append({
            "model": label, "source": "ours", "data": _data_label(rec), "AP": m.get("hand_ap"),
            "AP50": m.get("hand_ap50"), "AP75": m.get("hand_ap75"), "VOC AP50": m.get("hand_voc_ap50"),
            "frames/s": rec.get("speed", {}).get("fps_batch1"), "steps": rec["summary"].get("global_step"),
            "params (M)": rec["summary"].get("parameters", 0) / 1e6,
        })
    df = pd.DataFrame(rows, columns=["model", "source", "data", "AP", "AP (Oxford)", "AP50", "AP75", "VOC AP50",
                                     "frames/s", "steps", "params (M)"]).astype({"steps": "Int64"})
    notes = _notes(runs, stage, "paper A Table 1 = paper B Table III (Egohands AP@[.50:.95], frames/s on 2x TITAN RTX) "
                   "and Table IV (Oxford AP@[.50:.95])")
    paths = write_table(df, out_dir, "detection", "Hand detection (paper A Table 1, paper B Tables III-IV)", notes)
    return _finish(paths, runs, out_dir, "detection", labels)


def _assigns_sides(rec: dict[str, Any]) -> bool:
    """A run whose detector gives each hand a side: DuHandLocNet (body FK) or two classes left / right."""
    summary = rec.get("summary", {})
    return summary.get("model", {}).get("name") == "duhandlocnet" or summary.get("data", {}).get("classes") == "sides"


def detection_sides_table(records: list[dict[str, Any]], out_dir: Path, stage: str = "test") -> list[Path]:
    """Paper A Table 2: AP@0.5 of left hands, right hands and side-agnostic hands per run that assigns
    sides (one-class detectors without a body network are left out), beside DuHandLocNet's DualHands
    figures."""
    runs = [r for r in _detection_records(records, stage) if _assigns_sides(r)]
    if not runs:
        raise ValueError("no run assigns sides (DuHandLocNet or data.classes=sides) among the given metrics files")
    labels = [_model_label(r) for r in runs]
    rows = [{"model": "DuHandLocNet", "source": "paper (DualHands)", "left AP50": DUALHANDS_AP50["left"],
             "right AP50": DUALHANDS_AP50["right"], "hand AP50": DUALHANDS_AP50["hand"]}]
    for rec, label in zip(runs, labels):
        m = rec["metrics"][stage]
        rows.append({"model": label, "source": f"ours ({_data_label(rec)})", "left AP50": m.get("left_ap50"),
                     "right AP50": m.get("right_ap50"), "hand AP50": m.get("hand_ap50"),
                     "left AP": m.get("left_ap"), "right AP": m.get("right_ap"), "hand AP": m.get("hand_ap")})
    df = pd.DataFrame(rows)
    notes = _notes(runs, stage, "paper A Table 2 (DuHandLocNet on DualHands)") + [
        "left / right AP: a detection counts for a side when its assigned side (body FK point within the gate, "
        "else the class head) is that side; detectors without a side (one class, no body) are not listed.",
    ]
    paths = write_table(df, out_dir, "detection_sides", "Left / right hand AP@0.5 (paper A Table 2)", notes)
    return _finish(paths, runs, out_dir, "detection_sides", labels)


def fusion_table(records: list[dict[str, Any]], out_dir: Path, stage: str = "test") -> list[Path]:
    """Paper B Table V: one row per RGB-D input variant (the run's ``data.fusion``), ours beside the
    paper's 3MHand AP@[.50:.95] / AP@.5 / AP@.75."""
    runs = _detection_records(records, stage)
    order = list(FUSION_AP)
    fusion = {r["run_dir"]: r["summary"].get("data", {}).get("fusion") for r in runs}
    missing = [d for d, f in fusion.items() if f not in FUSION_AP]
    if missing:
        raise ValueError(f"runs without a known data.fusion ({sorted(FUSION_AP)}): {missing}")
    runs = sorted(runs, key=lambda r: order.index(fusion[r["run_dir"]]))
    labels = [FUSION_LABELS[fusion[r["run_dir"]]] for r in runs]
    rows = []
    for rec, label in zip(runs, labels):
        m = rec["metrics"][stage]
        paper = FUSION_AP[fusion[rec["run_dir"]]]
        rows.append({"input": label, "model": _model_label(rec), "AP (ours)": m.get("hand_ap"),
                     "AP50 (ours)": m.get("hand_ap50"), "AP75 (ours)": m.get("hand_ap75"),
                     "AP (paper)": paper[0], "AP50 (paper)": paper[1], "AP75 (paper)": paper[2]})
    df = pd.DataFrame(rows)
    ranges = sorted({(r["summary"]["data"].get("d_min"), r["summary"]["data"].get("d_max")) for r in runs}, key=str)
    notes = _notes(runs, stage, "paper B Table V (HandDetNet on 3MHand)") + [
        f"depth working range (mm): {', '.join(f'{a:g}-{b:g}' for a, b in ranges)}; near = bright (SPEC §3).",
    ]
    paths = write_table(df, out_dir, "fusion", "RGB-D early fusion (paper B Table V)", notes)
    return _finish(paths, runs, out_dir, "fusion", labels)
