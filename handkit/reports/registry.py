"""``handkit-report KIND``: the table builders by name.

Each is ``fn(records, out_dir, stage=..., force=False) -> paths`` (teleop: ``mix_benchmarks=``
instead of ``stage=``); ``force`` lets it overwrite report files that no handkit tool wrote.
The registry names ``module:function`` so that the command line knows the kinds before pandas and
matplotlib are imported; :func:`report_builder` imports the one asked for.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path

REPORTS: dict[str, str] = {
    "ablation": "handkit.reports.tables:pose3d_ablation",
    "detection": "handkit.reports.detection:detection_table",
    "detection_sides": "handkit.reports.detection:detection_sides_table",
    "fusion": "handkit.reports.detection:fusion_table",
    "gestures": "handkit.reports.gestures:gesture_tables",
    "teleop": "handkit.reports.teleop:teleop_b8",
}


def report_builder(kind: str) -> Callable[..., list[Path]]:
    """The builder function of report ``kind`` (KeyError naming the kinds when it is not one)."""
    if kind not in REPORTS:
        raise KeyError(f"report kind {kind!r} is not one of {sorted(REPORTS)}")
    module, _, name = REPORTS[kind].partition(":")
    return getattr(importlib.import_module(module), name)
