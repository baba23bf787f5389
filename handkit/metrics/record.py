"""The metrics file (``metrics.json``) every run and evaluation writes, and its reader.

Record: ``{"format": "handkit-metrics", "version", "task", "experiment", "dataset", "protocol",
"metrics": {stage: {name: float}}, "curves": {stage: {...}}, "summary": {...}}`` — ``stage`` is
``val``, ``test`` or a reference predictor such as ``test/mean_pose``.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from handkit.outputs import normal_mode

METRICS_FORMAT = "handkit-metrics"
METRICS_VERSION = 1
METRICS_FILE = "metrics.json"


def split_stage_metrics(flat: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """``{"test/mean_pose/auc": v}`` -> ``{"test/mean_pose": {"auc": v}}`` (last path part is the name)."""
    out: dict[str, dict[str, float]] = {}
    for key, value in flat.items():
        stage, _, name = str(key).rpartition("/")
        v = float(value)
        if stage and math.isfinite(v):
            out.setdefault(stage, {})[name] = v
    return out


def write_metrics(folder: str | os.PathLike, record: dict[str, Any]) -> Path:
    """Atomically write ``folder/metrics.json`` (temp file + rename)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    record = {"format": METRICS_FORMAT, "version": METRICS_VERSION, **record}
    fd, tmp = tempfile.mkstemp(prefix=".metrics-", suffix=".json", dir=folder)
    with os.fdopen(fd, "w") as f:
        json.dump(record, f, indent=2, sort_keys=True)
    normal_mode(tmp)
    path = folder / METRICS_FILE
    os.replace(tmp, path)
    return path


def read_metrics(path: str | os.PathLike) -> dict[str, Any]:
    """Read a metrics file (or the one inside a run folder).

    Raises ``FileNotFoundError`` / ``OSError`` naming the file when it cannot be read, and
    ``ValueError`` naming it when it is not a handkit metrics record: not UTF-8 text, not valid
    JSON (e.g. truncated), not a JSON object, no or another ``format``, another ``version``, or no
    ``metrics`` object. Every message is one line that starts with the file's path.
    """
    path = Path(path)
    if path.is_dir():
        path = path / METRICS_FILE
    try:
        data = path.read_bytes()
    except FileNotFoundError as e:
        raise FileNotFoundError(f"{path}: no such file") from e
    except OSError as e:
        raise OSError(f"{path}: cannot read the metrics file ({e.strerror or e})") from e
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text (byte {e.start}: {e.reason}); not a handkit metrics file") from e
    try:
        record = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e}); the file is truncated or corrupted") from e
    if not isinstance(record, dict):
        raise ValueError(  # noqa: TRY004 - a bad file, not a bad argument: one error type for callers
            f"{path}: not a handkit metrics file (the JSON is a {type(record).__name__}, not an object)")
    if "format" not in record:
        raise ValueError(f"{path}: not a handkit metrics file (no 'format' field)")
    if record.get("format") != METRICS_FORMAT:
        raise ValueError(f"{path}: not a handkit metrics file (format={record.get('format')!r})")
    if record.get("version") != METRICS_VERSION:
        raise ValueError(f"{path}: metrics version {record.get('version')} != {METRICS_VERSION}")
    if not isinstance(record.get("metrics"), dict):
        raise ValueError(f"{path}: metrics record has no 'metrics' object")  # noqa: TRY004
    return record
