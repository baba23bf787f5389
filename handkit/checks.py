"""Range checks for numbers where they enter (CLI options, config values): a ``ValueError`` that
names the setting and the accepted range, instead of NaN loops, divisions by zero or silent no-ops."""

from __future__ import annotations

import math
import numbers
from typing import Any


def check_number(name: str, value: Any, lo: float | None = None, hi: float | None = None, *,
                 integer: bool = False, lo_open: bool = False) -> Any:
    """Return ``value`` if it is a finite number (an integer with ``integer``) in ``[lo, hi]``
    (``(lo, hi]`` with ``lo_open``); else ValueError naming ``name``."""
    kind = "an integer" if integer else "a number"
    ok_type = isinstance(value, numbers.Integral if integer else numbers.Real) and not isinstance(value, bool)
    if not ok_type or not math.isfinite(value):
        raise ValueError(f"{name} must be {kind}{_range(lo, hi, lo_open)}, got {value!r}")
    if (lo is not None and (value <= lo if lo_open else value < lo)) or (hi is not None and value > hi):
        raise ValueError(f"{name} must be {kind}{_range(lo, hi, lo_open)}, got {value!r}")
    return value


def check_probability(name: str, value: Any) -> Any:
    """A probability in [0, 1]."""
    return check_number(name, value, 0.0, 1.0)


def check_loss_weights(name: str, loss: dict[str, Any]) -> None:
    """Every ``lambda_*`` weight in ``loss`` (nested dicts included) is a finite number >= 0."""
    for key, value in loss.items():
        if isinstance(value, dict):
            check_loss_weights(f"{name}.{key}", value)
        elif key.startswith("lambda_"):
            check_number(f"{name}.{key}", value, 0.0)


def _range(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if lo is None and hi is None:
        return ""
    if hi is None:
        return f" {'>' if lo_open else '>='} {lo}"
    if lo is None:
        return f" <= {hi}"
    return f" in {'(' if lo_open else '['}{lo}, {hi}]"
