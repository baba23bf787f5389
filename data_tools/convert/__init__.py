"""Dataset converters into the unified format: one module per dataset behind a small registry.

    from data_tools.convert import create_converter, run_conversion
    run_conversion(create_converter("freihand"), "/raw/FreiHAND_pub_v2", "data/freihand")
"""

from __future__ import annotations

import inspect
from typing import Any

from data_tools.convert.base import ConversionError, Converter, Record, Summary, run_conversion

CONVERTERS: dict[str, type[Converter]] = {}


def register_converter(cls: type[Converter]) -> type[Converter]:
    """Class decorator: make ``cls`` available as ``handkit-data convert <cls.name>``. Its help
    (``summary``, ``source``, ``layout``) must be set and ``option_help`` must describe exactly the
    keywords of its ``__init__``, so ``convert NAME --help`` cannot drift from the code."""
    if cls.name in CONVERTERS:
        raise ValueError(f"converter {cls.name!r} registered twice")
    empty = [a for a in ("summary", "source", "layout") if not getattr(cls, a)]
    if empty:
        raise ValueError(f"converter {cls.name!r}: set {', '.join(empty)} (shown by handkit-data convert {cls.name} --help)")
    keywords = _keywords(cls)
    if sorted(keywords) != sorted(cls.option_help):
        raise ValueError(f"converter {cls.name!r}: option_help describes {sorted(cls.option_help)}, "
                         f"__init__ takes {sorted(keywords)}")
    CONVERTERS[cls.name] = cls
    return cls


def _keywords(cls: type[Converter]) -> dict[str, Any]:
    """The keyword parameters of ``cls.__init__`` and their defaults (none for ``object.__init__``)."""
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    return {p.name: p.default for p in params if p.kind in kinds}


def option_defaults(name: str) -> dict[str, Any]:
    """The ``--option`` keys of converter ``name`` and their defaults (the keywords of its ``__init__``)."""
    return _keywords(CONVERTERS[name])


def create_converter(name: str, **options) -> Converter:
    """The converter ``name`` built with its keyword ``options`` (e.g. ``split_rule="random"`` for egohands)."""
    if name not in CONVERTERS:
        raise KeyError(f"unknown converter {name!r}; choose from {sorted(CONVERTERS)}")
    unknown = sorted(set(options) - set(option_defaults(name)))
    if unknown:
        known = ", ".join(option_defaults(name)) or "none"
        raise ValueError(f"converter {name!r} has no option {unknown[0]!r} (its options: {known}; "
                         f"handkit-data convert {name} --help)")
    try:
        return CONVERTERS[name](**options)
    except TypeError as e:
        raise ValueError(f"converter {name!r}: bad options {options} ({e})") from e


__all__ = ["CONVERTERS", "ConversionError", "Converter", "Record", "Summary", "create_converter", "option_defaults",
           "register_converter", "run_conversion"]

# converter modules register themselves on import
from data_tools.convert import (  # noqa: F401
    dexter_object,
    egodexter,
    egohands,
    fingerspelling5,
    freihand,
    ganerated,
    oxford,
    rhd,
)
