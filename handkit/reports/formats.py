"""Number formats of the report tables, one per kind of figure, used for Markdown and LaTeX (the CSV
keeps full precision).

Kinds (:data:`FORMATS`): ``frac`` (AP, AUC, PCK, fractions in [0, 1]: 3 decimals), ``pct`` (percent:
1 decimal), ``mm`` (1 decimal), ``ms`` (integer), ``s`` (seconds: 2 decimals), ``rad`` (3 decimals),
``int`` (counts, steps), ``fps`` (frames/s: integer from 10 up, else 1 decimal), ``sig3`` (3
significant digits, no exponent: millions of parameters, anything else). A cell holding a :class:`handkit.reports.seeds.Stat` of more than one
run shows ``mean ± std`` with both at the kind's decimals (``sig3``: the mean's).
"""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

from handkit.reports.seeds import Stat

#: kind -> fixed decimals ("fps", "sig3": by the value, see :func:`decimals`)
FORMATS: dict[str, int | str] = {"frac": 3, "pct": 1, "mm": 1, "ms": 0, "s": 2, "rad": 3, "int": 0, "fps": "fps",
                                 "sig3": "sig3"}
#: the kind of a float column no builder named
DEFAULT_KIND = "sig3"


def decimals(value: float, kind: str) -> int:
    """Decimals ``kind`` gives ``value`` (``sig3``: 3 significant digits, at least 0 decimals)."""
    if kind not in FORMATS:
        raise ValueError(f"unknown number format {kind!r} (one of {', '.join(FORMATS)})")
    fixed = FORMATS[kind]
    if isinstance(fixed, int):
        return fixed
    if fixed == "fps":
        return 0 if abs(value) >= 10 else 1
    if value == 0 or not math.isfinite(value):
        return 2
    return max(0, 2 - math.floor(math.log10(abs(value))))


def format_number(value: float, kind: str, places: int | None = None) -> str:
    """``value`` as text in ``kind`` (or with ``places`` decimals); non-finite values as ``nan`` / ``inf``."""
    value = float(value)
    if not math.isfinite(value):
        return str(value)
    text = f"{value:.{decimals(value, kind) if places is None else places}f}"
    return "0" + text[2:] if text.startswith("-0") and float(text) == 0 else text  # no "-0.000"


def is_missing(value: Any) -> bool:
    """None, NaN or pandas' NA."""
    return value is None or (pd.api.types.is_scalar(value) and bool(pd.isna(value)))


def format_cell(value: Any, kind: str | None) -> str:
    """One table cell: text unchanged, a number in ``kind`` (floats default to ``sig3``, integers stay
    integers), a seed :class:`Stat` as ``mean`` or ``mean ± std``; missing: empty."""
    if isinstance(value, Stat):
        if value.mean is None:
            return ""
        kind = kind or DEFAULT_KIND
        places = decimals(value.mean, kind)
        text = format_number(value.mean, kind, places)
        return text if value.std is None else f"{text} ± {format_number(value.std, kind, places)}"
    if isinstance(value, str):
        return value
    if is_missing(value):
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int) and kind is None:
        return str(value)
    if isinstance(value, (int, float)) or hasattr(value, "__float__"):
        if kind is None and float(value).is_integer() and not isinstance(value, float):
            return str(int(value))
        return format_number(float(value), kind or DEFAULT_KIND)
    return str(value)
