"""Dataset converters into the unified format: one module per dataset behind a small registry.

    from data_tools.convert import create_converter, run_conversion
    run_conversion(create_converter("freihand"), "/raw/FreiHAND_pub_v2", "data/freihand")
"""

from __future__ import annotations

from data_tools.convert.base import ConversionError, Converter, Record, Summary, run_conversion

CONVERTERS: dict[str, type[Converter]] = {}


def register_converter(cls: type[Converter]) -> type[Converter]:
    """Class decorator: make ``cls`` available as ``handkit-data convert <cls.name>``."""
    if cls.name in CONVERTERS:
        raise ValueError(f"converter {cls.name!r} registered twice")
    CONVERTERS[cls.name] = cls
    return cls


def create_converter(name: str, **options) -> Converter:
    """The converter ``name`` built with its keyword ``options`` (e.g. ``split_rule="random"`` for egohands)."""
    if name not in CONVERTERS:
        raise KeyError(f"unknown converter {name!r}; choose from {sorted(CONVERTERS)}")
    try:
        return CONVERTERS[name](**options)
    except TypeError as e:
        raise ValueError(f"converter {name!r}: bad options {options} ({e})") from e


__all__ = ["CONVERTERS", "ConversionError", "Converter", "Record", "Summary", "create_converter", "register_converter", "run_conversion"]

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
