"""Run a Hydra app's ``main`` in-process, as its console script would, and put logging back afterwards
(Hydra's job logging replaces the root logger's handlers with its console and ``<app>.log`` ones)."""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Callable, Iterator

from hydra.core.global_hydra import GlobalHydra

#: loggers whose handlers and flags Hydra's job logging (conf/hydra/default.yaml) changes
TOUCHED = ("", "lightning", "lightning.pytorch", "lightning.fabric")


@contextlib.contextmanager
def kept_logging() -> Iterator[None]:
    """Restore the handlers, level and propagation of :data:`TOUCHED` on exit (closing added handlers)."""
    saved = {name: (logging.getLogger(name).handlers[:], logging.getLogger(name).level,
                    logging.getLogger(name).propagate) for name in TOUCHED}
    try:
        yield
    finally:
        for name, (handlers, level, propagate) in saved.items():
            logger = logging.getLogger(name)
            for h in logger.handlers[:]:
                if h not in handlers:
                    logger.removeHandler(h)
                    h.close()
            for h in handlers:
                if h not in logger.handlers:
                    logger.addHandler(h)
            logger.setLevel(level)
            logger.propagate = propagate


def run_app(main: Callable[[], object], argv: list[str]) -> int:
    """``main()`` with ``sys.argv = argv``; the exit code Hydra ends with (0 when it returns)."""
    old_argv = sys.argv
    GlobalHydra.instance().clear()
    sys.argv = argv
    try:
        with kept_logging():
            main()
        return 0
    except SystemExit as e:
        return int(e.code or 0)
    finally:
        sys.argv = old_argv
        GlobalHydra.instance().clear()
