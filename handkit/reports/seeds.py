"""Runs that repeat one setting with different seeds: grouping, mean ± standard deviation, and the
test of a row against the table's baseline row.

A run's settings are its metrics record without results (``metrics``, ``curves``, ``speed``, the
summary's counters and timings) and without its seed (``reproducibility.seed``, ``summary.seed``),
plus its folder's ``config.yaml`` (every ``handkit-train`` / ``handkit-teleop`` run writes it)
without the seed, the output paths (``paths``, values naming the
run folder) and ``ckpt_path``. Runs whose settings are equal are one row; each row's numbers are the
mean over its runs with the sample standard deviation (ddof 1) and n. Runs with the same seed (or
none recorded) are never one row's repeats.

Significance (:func:`versus_baseline`): Welch's t-test (``scipy.stats.ttest_ind(equal_var=False)``,
two-sided) of the row's per-seed values against the baseline row's; the difference exceeds the seed
spread when p < :data:`ALPHA`. A row or baseline with n = 1 has no spread and is not tested.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from scipy import stats

ALPHA = 0.05
#: record keys that are results or bookkeeping, never settings
RECORD_RESULTS = ("format", "version", "metrics", "curves", "speed", "run_dir", "metrics_file")
#: summary keys that are results (counters, timings), never settings
SUMMARY_RESULTS = ("global_step", "epochs", "fit_seconds", "parameters", "frames", "sim_seconds", "wall_seconds",
                   "realtime_factor", "task_details", "rendered_frames", "seed")
#: config.yaml keys that are no setting of the numbers: the seed, where outputs go, a resumed checkpoint
CONFIG_IGNORED = ("seed", "paths", "ckpt_path")
CONFIG_FILE = "config.yaml"
RULE = (f"Welch's t-test (scipy.stats.ttest_ind, equal_var=False, two-sided) of a row's per-seed values against "
        f"the baseline row's; 'exceeds the seed spread' when p < {ALPHA}; rows or baselines with n=1 have no "
        "spread and are not tested")


def run_config(rec: dict[str, Any]) -> dict[str, Any] | None:
    """The run folder's ``config.yaml`` as a dict (None when absent or unreadable)."""
    path = Path(str(rec.get("run_dir", ""))) / CONFIG_FILE
    try:
        config = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    return config if isinstance(config, dict) else None


def run_seed(rec: dict[str, Any]) -> int | None:
    """The seed of a run: the record's ``reproducibility.seed`` (handkit-train), ``summary.seed``
    (handkit-teleop) or ``seed``, else its ``config.yaml``'s ``seed``."""
    for value in ((rec.get("reproducibility") or {}).get("seed"), (rec.get("summary") or {}).get("seed"),
                  rec.get("seed"), (run_config(rec) or {}).get("seed")):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return int(value)
    return None


def _flatten(value: Any, prefix: str, out: dict[str, str]) -> None:
    if isinstance(value, dict) and value:
        for k, v in value.items():
            _flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    else:
        out[prefix] = json.dumps(value, sort_keys=True, default=str)


def run_settings(rec: dict[str, Any]) -> dict[str, str]:
    """Everything that defines a run except its seed and its outputs, flattened: ``record.<key>`` from
    the metrics record, ``config.<key>`` from ``config.yaml``; values as compact JSON."""
    record = {k: v for k, v in rec.items() if k not in RECORD_RESULTS}
    record["summary"] = {k: v for k, v in (rec.get("summary") or {}).items() if k not in SUMMARY_RESULTS}
    if isinstance(rec.get("reproducibility"), dict):  # the seed is what varies; mode, threads, versions stay
        record["reproducibility"] = {k: v for k, v in rec["reproducibility"].items() if k != "seed"}
    flat: dict[str, str] = {}
    _flatten(record, "record", flat)
    config = run_config(rec)
    if config is not None:
        outputs = {str(v) for v in ((config.get("paths") or {}).get("output_dir"), rec.get("run_dir")) if v}
        conf: dict[str, str] = {}
        _flatten({k: v for k, v in config.items() if k not in CONFIG_IGNORED}, "config", conf)
        flat |= {k: v for k, v in conf.items() if not any(o in v for o in outputs)}
    return flat


def group_runs(runs: Iterable[dict[str, Any]], key: Callable[[dict[str, Any]], Any] | None = None,
               ) -> list[list[dict[str, Any]]]:
    """Runs with equal :func:`run_settings` (and equal ``key(rec)`` when given) and different seeds as
    groups, in the order of their first run, each ordered by seed. A run repeating a group's seed, or
    without a recorded seed, starts a group of its own (it differs in something not recorded, or is
    a rerun: not another seed)."""
    groups: list[list[dict[str, Any]]] = []
    by_settings: dict[str, list[list[dict[str, Any]]]] = {}
    for rec in runs:
        ident = json.dumps([run_settings(rec), None if key is None else key(rec)], sort_keys=True, default=str)
        seed = run_seed(rec)
        candidates = by_settings.setdefault(ident, [])
        group = next((g for g in candidates if seed is not None and seed not in {run_seed(r) for r in g}), None)
        if group is None:
            group = []
            candidates.append(group)
            groups.append(group)
        group.append(rec)
    return [sorted(g, key=lambda r: run_seed(r) or 0) for g in groups]


def differing_settings(groups: Sequence[Sequence[dict[str, Any]]]) -> list[dict[str, str]]:
    """Per group, the settings whose values differ between the groups (``{key: value}``; a key that
    one group lacks reads ``(absent)``)."""
    settings = [run_settings(g[0]) for g in groups]
    keys = sorted({k for s in settings for k in s})
    varying = [k for k in keys if len({s.get(k, "(absent)") for s in settings}) > 1]
    return [{k: s.get(k, "(absent)") for k in varying} for s in settings]


@dataclass(frozen=True)
class Stat:
    """One table cell over a group of runs: ``values`` (one per run, None where the run lacks the
    number) and their ``seeds``; ``mean``, ``std`` (sample, ddof 1; None for n < 2), ``n``."""

    values: tuple[float | None, ...]
    seeds: tuple[int | None, ...]

    @property
    def finite(self) -> list[float]:
        return [float(v) for v in self.values if v is not None and math.isfinite(float(v))]

    @property
    def n(self) -> int:
        return len(self.finite)

    @property
    def mean(self) -> float | None:
        vals = self.finite
        return sum(vals) / len(vals) if vals else None

    @property
    def std(self) -> float | None:
        vals = self.finite
        if len(vals) < 2:
            return None
        m = sum(vals) / len(vals)
        return math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1))

    def __float__(self) -> float:
        return math.nan if self.mean is None else self.mean


def stat(group: Sequence[dict[str, Any]], get: Callable[[dict[str, Any]], Any]) -> Stat:
    """``get(run)`` over the group's runs."""
    values = []
    for rec in group:
        v = get(rec)
        values.append(None if v is None or isinstance(v, (str, bool)) else float(v))
    return Stat(tuple(values), tuple(run_seed(r) for r in group))


def seeds_label(group: Sequence[dict[str, Any]]) -> str:
    """``"3 (seeds 0, 1, 2)"``; ``"1 (seed 0)"``; seeds not recorded: ``"2 (seeds not recorded)"``."""
    seeds = [run_seed(r) for r in group]
    if all(s is None for s in seeds):
        return f"{len(group)} (seed{'s' if len(group) > 1 else ''} not recorded)"
    shown = ", ".join("?" if s is None else str(s) for s in seeds)
    return f"{len(group)} (seed{'s' if len(group) > 1 else ''} {shown})"


def welch_p(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided p of Welch's t-test of two rows' per-seed values (:data:`RULE`); nan where the
    test is undefined (identical values)."""
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def versus_baseline(row: Stat, base: Stat | None, is_baseline: bool = False, higher_is_better: bool = True,
                    places: int = 3) -> str:
    """The row's difference to the baseline (``places`` decimals) and whether it exceeds the seed
    spread (:data:`RULE`)."""
    if is_baseline:
        return "baseline" + ("" if row.n > 1 else " (n=1, no spread)")
    if base is None or base.mean is None or row.mean is None:
        return "no baseline row" if base is None else "not compared (no value)"
    diff = row.mean - base.mean
    text = f"{diff:+.{places}f}"
    if row.n < 2 or base.n < 2:
        return f"{text}; n=1, no spread" if row.n < 2 else f"{text}; baseline n=1, no spread"
    p = welch_p(row.finite, base.finite)
    if not math.isfinite(p):
        return f"{text}; identical values, no spread"
    if p >= ALPHA:
        return f"{text}; p={p:.2g} >= {ALPHA}: within the seed spread"
    better = (diff > 0) == higher_is_better
    return f"{text}; p={p:.2g} < {ALPHA}: exceeds the seed spread ({'better' if better else 'worse'})"


#: how :func:`order_step` judges one step of a paper's ordering
ORDER_RULE = f"Welch's t-test of the two rows' per-seed values, two-sided, p < {ALPHA}"


def order_step(lower: Sequence[float], higher: Sequence[float]) -> tuple[str, str]:
    """One step of a paper's ordering, ``lower`` < ``higher`` (each row's per-seed values), against
    our seed spread (:data:`ORDER_RULE`): ``reproduced`` (ours higher, p < ALPHA), ``reversed``
    (ours lower, p < ALPHA) or ``unresolved`` (p >= ALPHA, or a row with n < 2); with the mean
    difference and p."""
    lo, hi = [float(v) for v in lower], [float(v) for v in higher]
    if not lo or not hi:
        return "unresolved", "no value"
    diff = sum(hi) / len(hi) - sum(lo) / len(lo)
    if len(lo) < 2 or len(hi) < 2:
        return "unresolved", f"{diff:+.3f}, n=1: no spread"
    p = welch_p(hi, lo)
    if not math.isfinite(p):
        return "unresolved", f"{diff:+.3f}, identical values"
    if p >= ALPHA:
        return "unresolved", f"{diff:+.3f}, p={p:.2g}"
    return ("reproduced" if diff > 0 else "reversed"), f"{diff:+.3f}, p={p:.2g}"


def per_seed(value: Stat) -> str:
    """The per-seed values of a cell at full precision, ``;``-separated in the order of its seeds."""
    return ";".join("" if v is None else repr(float(v)) for v in value.values)


#: the table columns a multi-seed table adds beside our rows
SEEDS_COL = "runs (seeds)"


def _short(key: str) -> str:
    return key.removeprefix("record.").removeprefix("config.")


def group_labels(groups: Sequence[Sequence[dict[str, Any]]], labels: Sequence[str]) -> list[str]:
    """``labels`` of the groups, where two groups share a label with the settings that tell them
    apart appended (``"+cascade [task.optimizer.lr=0.001]"``, at most 3 keys shown)."""
    diffs = differing_settings(groups)
    out = []
    for label, diff in zip(labels, diffs):
        same = [j for j, lab in enumerate(labels) if lab == label]
        keys = [k for k in diff if len(same) > 1 and len({diffs[j].get(k) for j in same}) > 1]
        if keys:
            shown = ", ".join(f"{_short(k)}={diff[k].strip(chr(34))}" for k in keys[:3])
            label += f" [{shown}{', ...' if len(keys) > 3 else ''}]"
        out.append(label)
    return out


def spread_columns(groups: Sequence[Sequence[dict[str, Any]]], tested: Sequence[Stat],
                   baseline: int | Sequence[int | None] | None, what: str, higher_is_better: bool = True,
                   places: int = 3) -> tuple[dict[str, list[str]], list[str]]:
    """The columns a table of seed groups adds to our rows, and its notes line.

    With some group of more than one run: ``runs (seeds)`` and ``vs baseline: <what>`` (per row, the
    difference of ``tested`` to the ``baseline`` group's and whether it exceeds the seed spread,
    :func:`versus_baseline`; ``baseline`` a list: each row's own baseline index); with one run per row:
    no column, a note saying so.
    """
    if all(len(g) == 1 for g in groups):
        return {}, [("one run per row (n=1): no seed spread is shown and no row is tested against another; repeat "
                    "the runs with seed=0,1,2 (handkit-train -m ... seed=0,1,2) for mean ± std over seeds.")]
    col = f"vs baseline: {what}"
    bases = list(baseline) if isinstance(baseline, Sequence) else [baseline] * len(tested)
    cells = {SEEDS_COL: [seeds_label(g) for g in groups],
             col: [versus_baseline(t, None if b is None else tested[b], i == b, higher_is_better, places)
                   for i, (t, b) in enumerate(zip(tested, bases))]}
    counts = sorted({len(g) for g in groups})
    note = (f"seeds: runs equal in every recorded setting but the seed (metrics record without results + config.yaml "
            f"without seed, output paths and ckpt_path) form one row; its numbers are mean ± sample standard "
            f"deviation over the runs (n = {'/'.join(map(str, counts))} per row, seeds in `{SEEDS_COL}`; the CSV "
            f"holds each run's value in the `... per seed` columns). `{col}`: {RULE}.")
    return cells, [note]
