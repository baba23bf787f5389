"""Summary counts of a dataset folder: :func:`dataset_stats` computes, :func:`print_stats` shows."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pandas as pd
from rich.console import Console
from rich.table import Table

from handkit.data.schema import read_dataset
from handkit.skeleton import SIDES


def _counts(values) -> dict[str, int]:
    s = pd.Series(values, dtype=object).dropna()
    return {str(k): int(v) for k, v in s.value_counts().sort_index().items()}


def _summary(values: np.ndarray) -> dict[str, float | None]:
    v = values[np.isfinite(values)]
    if len(v) == 0:
        return {"min": None, "median": None, "mean": None, "max": None}
    return {"min": float(v.min()), "median": float(np.median(v)), "mean": float(v.mean()), "max": float(v.max())}


def _fraction(mask: np.ndarray) -> float | None:
    return float(mask.mean()) if len(mask) else None


def _present(tab, name: str) -> np.ndarray:
    return ~np.asarray(tab.column(name).is_null().to_numpy(zero_copy_only=False), bool)


def _keypoints(ds, kp: str) -> dict[str, Any]:
    """Share of hands with ``kp``, mean annotated joints per such hand, and counts of each state code."""
    present = _present(ds.instances, kp)
    state = ds.array("instances", f"{kp}_state")
    annotated = (state > 0).sum(axis=1)[present]
    codes, counts = np.unique(state[present], return_counts=True)
    return {
        "fraction": _fraction(present),
        "mean_annotated_joints": float(annotated.mean()) if len(annotated) else None,
        "state_counts": {str(int(c)): int(n) for c, n in zip(codes, counts)},
    }


def dataset_stats(root: str | os.PathLike) -> dict[str, Any]:
    """JSON-ready counts: splits, hands per split x side, gestures, keypoint coverage, depth/mask, boxes."""
    ds = read_dataset(root)
    samples = ds.samples.select(["sample_id", "split", "gesture"]).to_pandas()
    inst = ds.instances.select(["sample_id", "hand_side", "gesture", "is_difficult"]).to_pandas()
    inst = inst.merge(samples[["sample_id", "split"]].drop_duplicates("sample_id"), on="sample_id", how="left")
    hands = {
        str(split): {side: int((group["hand_side"] == side).sum()) for side in SIDES}
        for split, group in inst.groupby(inst["split"].fillna("<no sample>"), sort=True)
    }
    box = ds.array("instances", "bbox_xyxy").astype(np.float64)
    w, h = box[:, 2] - box[:, 0], box[:, 3] - box[:, 1]
    return {
        "dataset": ds.manifest.get("dataset"),
        "num_samples": len(samples),
        "num_instances": len(inst),
        "num_bodies": 0 if ds.bodies is None else len(ds.bodies),
        "samples_per_split": _counts(samples["split"]),
        "hands_per_split_side": hands,
        "gestures": {"sample": _counts(samples["gesture"]), "instance": _counts(inst["gesture"])},
        "keypoints": {"kp2d": _keypoints(ds, "kp2d"), "kp3d": _keypoints(ds, "kp3d")},
        "availability": {
            "depth": _fraction(_present(ds.samples, "depth_path")),
            "mask": _fraction(_present(ds.samples, "mask_path")),
            "K": _fraction(_present(ds.samples, "K")),
        },
        "boxes": {
            "width_px": _summary(w),
            "height_px": _summary(h),
            "sqrt_area_px": _summary(np.sqrt(np.clip(w * h, 0, None))),
            "difficult_fraction": _fraction(inst["is_difficult"].to_numpy(bool)),
        },
    }


def _num(v: float | None, pct: bool = False) -> str:
    if v is None:
        return "-"
    if pct:
        return f"{100 * v:.1f}%"
    return str(v) if isinstance(v, int) else f"{v:.1f}"


def _add_counts(console: Console, title: str, counts: dict[str, int], label: str) -> None:
    if not counts:
        console.print(f"{title}: none")
        return
    table = Table(title=title)
    table.add_column(label)
    table.add_column("count", justify="right")
    for key, n in counts.items():
        table.add_row(key, str(n))
    console.print(table)


def print_stats(stats: dict[str, Any], console: Console | None = None) -> None:
    """Rich tables of :func:`dataset_stats`' result."""
    console = console or Console()
    console.print(
        f"[bold]{stats['dataset']}[/bold]: {stats['num_samples']} samples, "
        f"{stats['num_instances']} hands, {stats['num_bodies']} bodies"
    )
    _add_counts(console, "samples per split", stats["samples_per_split"], "split")

    hands = Table(title="hands per split x side")
    hands.add_column("split")
    for side in SIDES:
        hands.add_column(side, justify="right")
    hands.add_column("total", justify="right")
    for split, by_side in stats["hands_per_split_side"].items():
        hands.add_row(split, *(str(by_side[s]) for s in SIDES), str(sum(by_side.values())))
    console.print(hands)

    _add_counts(console, "gestures (samples)", stats["gestures"]["sample"], "gesture")
    _add_counts(console, "gestures (hands)", stats["gestures"]["instance"], "gesture")

    kp = Table(title="keypoint coverage (hands)")
    for name in ("", "with keypoints", "mean annotated joints", "states 0/1/2/3"):
        kp.add_column(name, justify="right" if name else "left")
    for name, k in stats["keypoints"].items():
        states = "/".join(str(k["state_counts"].get(str(c), 0)) for c in range(4))
        kp.add_row(name, _num(k["fraction"], pct=True), _num(k["mean_annotated_joints"]), states)
    console.print(kp)

    avail = stats["availability"]
    console.print(
        "samples with depth " + _num(avail["depth"], pct=True)
        + ", mask " + _num(avail["mask"], pct=True) + ", K " + _num(avail["K"], pct=True)
    )

    boxes = Table(title="boxes (px)")
    for name in ("", "min", "median", "mean", "max"):
        boxes.add_column(name, justify="right" if name else "left")
    for name in ("width_px", "height_px", "sqrt_area_px"):
        s = stats["boxes"][name]
        boxes.add_row(name, *(_num(s[k]) for k in ("min", "median", "mean", "max")))
    console.print(boxes)
    console.print("difficult hands " + _num(stats["boxes"]["difficult_fraction"], pct=True))
