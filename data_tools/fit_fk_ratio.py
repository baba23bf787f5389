"""Fit r of the body FK hand point ``P_hand = P_wrist + r (P_wrist - P_elbow)`` (SPEC §2) on a
dataset with bodies and hands: ``handkit-data fit-fk-ratio DATASET``.

Every hand instance with side left / right and a ``body_id`` whose wrist and elbow of that side
(:data:`handkit.skeleton.BODY_ARM_CHAINS`) are annotated gives one pair: its 2D centre c (the box
centre, or the mean of its annotated 2D joints) and the forearm w - e. The least-squares ratio
minimising ``sum ||c - (w + r (w - e))||^2`` is, in closed form,
``r = sum (c - w) . (w - e) / sum ||w - e||^2``. The fit is in image px: r is the ratio the model
(``model.fk_ratio``) applies to its 2D body keypoints.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from handkit.data.schema import read_dataset
from handkit.outputs import atomic_output_file, check_output_file
from handkit.skeleton import BODY_ARM_CHAINS, BODY_FORMAT, NUM_BODY_KEYPOINTS

TOOL = "handkit-data fit-fk-ratio"
HAND_CENTERS = ("bbox", "kp2d")
#: Why a hand does not enter the fit, in the order the checks run (a hand counts under the first).
SKIP_REASONS = (
    "no body",                      # body_id null, or the dataset has no bodies table
    "body_id not found",            # no body row with that id in the hand's image (validate reports it)
    "side unknown",
    f"body not {BODY_FORMAT}",        # another keypoint set, or not 10 keypoints
    "wrist/elbow missing",          # kp2d_state 0 or a non-finite coordinate
    "hand centre missing",          # non-finite box, or (kp2d) no annotated finite 2D joint
    "zero forearm",                 # wrist == elbow in the image
)
GROUPS = ("left", "right", "all")
#: forearms shorter than this (px) count as zero: r is undefined for them
MIN_FOREARM_PX = 1e-6


def _list_rows(col: pa.ChunkedArray, size: int, keep: np.ndarray, dtype) -> tuple[np.ndarray, np.ndarray]:
    """Rows of a variable-length list column as a (rows, size) array and which rows were read:
    rows not ``keep`` or of another length are NaN / 0."""
    arr = col.combine_chunks()
    lengths = pc.fill_null(pc.list_value_length(arr), 0).to_numpy(zero_copy_only=False)
    ok = keep & (lengths == size)
    out = np.full((len(arr), size), np.nan if np.issubdtype(dtype, np.floating) else 0, dtype)
    if ok.any():
        out[ok] = arr.filter(pa.array(ok)).flatten().to_numpy(zero_copy_only=False).reshape(-1, size)
    return out, ok


def _bodies(bodies: pa.Table | None) -> tuple[np.ndarray, ...]:
    """body_id (B,), sample_id (B,), "a BODY_FORMAT body with 10 keypoints" (B,), kp2d (B + 1, 10, 2)
    and kp2d_state (B + 1, 10); the extra last row (NaN, state 0) stands for "no body"."""
    if bodies is None:
        ids, sample_ids, fmt_ok = np.zeros(0, np.int64), np.zeros(0, object), np.zeros(0, bool)
        kp, state = np.zeros((0, 2 * NUM_BODY_KEYPOINTS)), np.zeros((0, NUM_BODY_KEYPOINTS), np.uint8)
    else:
        ids = np.asarray(bodies.column("body_id").to_numpy(), np.int64)
        sample_ids = np.asarray(bodies.column("sample_id").to_pylist(), object)
        is_format = pc.fill_null(pc.equal(bodies.column("format"), BODY_FORMAT), False)
        fmt_ok = np.asarray(is_format.to_numpy(), bool)
        kp, kp_ok = _list_rows(bodies.column("kp2d"), 2 * NUM_BODY_KEYPOINTS, fmt_ok, np.float64)
        state, state_ok = _list_rows(bodies.column("kp2d_state"), NUM_BODY_KEYPOINTS, fmt_ok, np.uint8)
        fmt_ok = kp_ok & state_ok
    kp = np.concatenate([kp, np.full((1, 2 * NUM_BODY_KEYPOINTS), np.nan)]).reshape(-1, NUM_BODY_KEYPOINTS, 2)
    state = np.concatenate([state, np.zeros((1, NUM_BODY_KEYPOINTS), np.uint8)])
    return ids, sample_ids, fmt_ok, kp, state


def _body_rows(body_id: np.ndarray, has_link: np.ndarray, sample_id: np.ndarray, ids: np.ndarray,
               body_samples: np.ndarray) -> np.ndarray:
    """Row of each hand's body (the first with that body_id, in the hand's own sample); len(ids)
    (the "no body" row of :func:`_bodies`) where there is none."""
    if len(ids) == 0:
        return np.full(len(body_id), 0, np.int64)
    uniq, first = np.unique(ids, return_index=True)
    pos = np.searchsorted(uniq, body_id).clip(0, len(uniq) - 1)
    row = first[pos]
    found = has_link & (uniq[pos] == body_id) & (body_samples[row] == sample_id)
    return np.where(found, row, len(ids))


def _hand_centres(ds, rows: np.ndarray, rule: str) -> np.ndarray:
    """(n, 2) centre of each selected hand by ``rule``; NaN where it cannot be computed."""
    if rule == "bbox":
        box = ds.array("instances", "bbox_xyxy").astype(np.float64)[rows]
        return (box[:, :2] + box[:, 2:]) / 2
    kp = ds.array("instances", "kp2d").astype(np.float64)[rows]
    ok = (ds.array("instances", "kp2d_state")[rows] > 0) & np.isfinite(kp).all(axis=2)
    count = ok.sum(axis=1)
    total = np.where(ok[..., None], kp, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count[:, None] > 0, total / count[:, None], np.nan)


def _summary(r: float, c: np.ndarray, w: np.ndarray, e: np.ndarray) -> dict[str, Any]:
    """Hands, the group's own least-squares r, and residuals of the pooled ``r`` (px, / forearm)."""
    if len(c) == 0:
        return {"hands": 0, "fk_ratio": None, "residual_px": {"median": None, "p90": None},
                "residual_rel_forearm": {"median": None, "p90": None}, "forearm_px_median": None}
    fore = w - e
    own = float(((c - w) * fore).sum() / (fore * fore).sum())
    res = np.linalg.norm(c - (w + r * fore), axis=1)
    rel = res / np.linalg.norm(fore, axis=1)
    return {
        "hands": len(c),
        "fk_ratio": own,
        "residual_px": {"median": float(np.median(res)), "p90": float(np.percentile(res, 90))},
        "residual_rel_forearm": {"median": float(np.median(rel)), "p90": float(np.percentile(rel, 90))},
        "forearm_px_median": float(np.median(np.linalg.norm(fore, axis=1))),
    }


def fit_fk_ratio(root: str | os.PathLike, splits: Sequence[str] | None = None,
                 hand_center: str = "bbox") -> dict[str, Any]:
    """Least-squares FK ratio of the dataset folder ``root`` (optionally only ``splits``) -> a
    JSON-ready dict: ``fk_ratio``, ``hands_used``, ``skipped`` {reason: count}, per-side ``groups``
    (left / right / all: hands, own r, residual median / p90 in px and relative to the forearm
    length), ``config`` (the override to use). ValueError naming the dataset file when no hand
    qualifies."""
    if hand_center not in HAND_CENTERS:
        raise ValueError(f"hand_center must be one of {HAND_CENTERS}, got {hand_center!r}")
    root = Path(root)
    ds = read_dataset(root)
    inst = ds.instances
    sample_of = np.asarray(inst.column("sample_id").to_pylist(), object)
    selected = np.ones(inst.num_rows, bool)
    if splits:
        known = sorted(set(ds.samples.column("split").to_pylist()))
        unknown = sorted(set(splits) - set(known))
        if unknown:
            raise ValueError(f"{root / 'samples.parquet'}: no split {', '.join(map(repr, unknown))}; "
                             f"the dataset has {', '.join(map(repr, known)) or 'no samples'}")
        in_split = pc.is_in(ds.samples.column("split"), pa.array(list(splits), pa.string()))
        wanted = ds.samples.filter(in_split).column("sample_id")
        selected = pc.is_in(inst.column("sample_id"), wanted.combine_chunks()).to_numpy(zero_copy_only=False)
    rows = np.flatnonzero(selected)
    n = len(rows)
    side = np.asarray(inst.column("hand_side").to_pylist(), object)[rows]
    link = inst.column("body_id")
    has_link = np.asarray(pc.is_valid(link).to_numpy(zero_copy_only=False), bool)[rows]
    body_id = np.asarray(pc.fill_null(link, -1).to_numpy(zero_copy_only=False), np.int64)[rows]

    b_ids, b_samples, b_fmt, b_kp, b_state = _bodies(ds.bodies)
    brow = _body_rows(body_id, has_link, sample_of[rows], b_ids, b_samples)
    found = brow < len(b_ids)  # a body_id of no body, or of a body in another image, is no link
    fmt_ok = np.append(b_fmt, False)[brow]

    is_side = np.isin(side, list(BODY_ARM_CHAINS))
    wi = np.where(side == "left", BODY_ARM_CHAINS["left"][0], BODY_ARM_CHAINS["right"][0])
    ei = np.where(side == "left", BODY_ARM_CHAINS["left"][1], BODY_ARM_CHAINS["right"][1])
    w, e = b_kp[brow, wi], b_kp[brow, ei]
    arm_ok = ((b_state[brow, wi] > 0) & (b_state[brow, ei] > 0)
              & np.isfinite(w).all(axis=1) & np.isfinite(e).all(axis=1))
    c = _hand_centres(ds, rows, hand_center)
    centre_ok = np.isfinite(c).all(axis=1)
    with np.errstate(invalid="ignore"):
        fore_ok = np.linalg.norm(w - e, axis=1) >= MIN_FOREARM_PX

    checks = (has_link, found, is_side, fmt_ok, arm_ok, centre_ok, fore_ok)
    remaining = np.ones(n, bool)
    skipped = {}
    for reason, passed in zip(SKIP_REASONS, checks, strict=True):
        fail = remaining & ~passed
        skipped[reason] = int(fail.sum())
        remaining &= passed
    used = remaining
    if not used.any():
        reasons = ", ".join(f"{k}: {v}" for k, v in skipped.items() if v) or "the selection holds no hand"
        where = root / ("bodies.parquet" if ds.bodies is None else "instances.parquet")
        what = "the dataset has no bodies table; " if ds.bodies is None else ""
        in_splits = f" in split {', '.join(splits)}" if splits else ""
        raise ValueError(f"{where}: no hand qualifies for the FK ratio fit ({what}{n} hands{in_splits}; "
                         f"{reasons}); it needs hands with side left/right linked by body_id to a body "
                         "whose wrist and elbow of that side are annotated")
    c, w, e, side = c[used], w[used], e[used], side[used]
    fore = w - e
    r = float(((c - w) * fore).sum() / (fore * fore).sum())
    groups = {g: _summary(r, *(a[side == g] if g != "all" else a for a in (c, w, e))) for g in GROUPS}
    return {
        "dataset": str(root.resolve()),
        "splits": list(splits) if splits else None,
        "hand_center": hand_center,
        "fk_ratio": r,
        "hands_total": n,
        "hands_used": int(used.sum()),
        "skipped": skipped,
        "groups": groups,
        "config": f"model.fk_ratio={r:.4f}",
    }


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def report_lines(fit: dict[str, Any]) -> list[str]:
    """The fit as printable lines."""
    splits = ", ".join(fit["splits"]) if fit["splits"] else "all"
    lines = [
        f"{fit['dataset']} (splits: {splits}; hand centre: {fit['hand_center']})",
        f"r = {fit['fk_ratio']:.4f} from {fit['hands_used']} of {fit['hands_total']} hands",
    ]
    skipped = {k: v for k, v in fit["skipped"].items() if v}
    lines.append("skipped: " + (", ".join(f"{k} {v}" for k, v in skipped.items()) if skipped else "none"))
    lines.append(f"{'side':<6} {'hands':>6} {'own r':>7} {'res px med':>10} {'p90':>8} "
                 f"{'res/forearm med':>15} {'p90':>6}")
    for g in GROUPS:
        s = fit["groups"][g]
        px, rel = s["residual_px"], s["residual_rel_forearm"]
        lines.append(
            f"{g:<6} {s['hands']:>6} {_fmt(s['fk_ratio'], '7.4f')} {_fmt(px['median'], '10.2f')} "
            f"{_fmt(px['p90'], '8.2f')} {_fmt(rel['median'], '15.3f')} {_fmt(rel['p90'], '6.3f')}"
        )
    lines.append(f"residuals use the pooled r; use it with: {fit['config']}")
    return lines


def check_fit_output(out: str | os.PathLike, root: str | os.PathLike, force: bool = False) -> Path:
    """Refuse ``out`` before the fit runs: inside the dataset folder, or a file no handkit tool wrote."""
    return check_output_file(out, inputs=[root], force=force)


def write_fit(fit: dict[str, Any], out: str | os.PathLike, root: str | os.PathLike,
              force: bool = False) -> Path:
    """Write ``fit`` as JSON to ``out`` through the output guard (never into the dataset folder)."""
    with atomic_output_file(out, TOOL, inputs=[root], force=force) as tmp:
        tmp.write_text(json.dumps(fit, indent=2) + "\n", encoding="utf-8")
    return Path(out).resolve()
