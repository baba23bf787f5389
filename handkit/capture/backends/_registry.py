"""The capture-backend registry, a leaf module each backend file imports: ``@register_backend(name)``
on a class whose instances map a :class:`~handkit.capture.types.Frame` to its hands."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from handkit.capture.types import Frame, HandDetection


class CaptureBackend(Protocol):
    """``detect(frame) -> list[HandDetection]`` (any order, at most one per side is kept by the
    tracker); ``name`` says which backend and models made them (written into the stream header)."""

    name: str

    def detect(self, frame: Frame) -> list[HandDetection]: ...


_REGISTRY: dict[str, Callable[..., CaptureBackend]] = {}


def register_backend(name: str) -> Callable:
    """Decorator registering a backend class / factory under ``name`` (unique)."""

    def decorator(factory: Callable[..., CaptureBackend]) -> Callable[..., CaptureBackend]:
        if name in _REGISTRY:
            raise ValueError(f"capture backend {name!r} is already registered")
        _REGISTRY[name] = factory
        return factory

    return decorator


def create_backend(name: str, **kwargs) -> CaptureBackend:
    """Build the registered backend ``name`` with its keyword arguments (its config group)."""
    if name not in _REGISTRY:
        raise KeyError(f"unknown capture backend {name!r}; registered: {list_backends()}")
    return _REGISTRY[name](**kwargs)


def list_backends() -> list[str]:
    """Sorted names of the registered backends."""
    return sorted(_REGISTRY)
