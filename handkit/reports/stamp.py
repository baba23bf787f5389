"""The provenance stamp every written report carries: the command that produced it, the handkit
version, the git commit of the code (``-dirty`` when tracked files differ from it) and the
report-format version, one line at the end of the Markdown::

    _Produced by `handkit-report ablation runs/demo_pose3d --out reports/` with handkit 0.1.0 at commit 3ea5d5d; report format 2._

:data:`REPORT_FORMAT` goes up when what a report means changes (a metric's definition, a column,
a protocol); ``tests/test_report_stamps.py`` then fails on every committed report stamped with an
older one until it is regenerated.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import handkit

#: The report format the current code writes (2: the first stamped reports).
REPORT_FORMAT = 2
#: What reports and benchmarks write (pathspecs): changes there do not make the code dirty.
OUTPUTS = (":(exclude)reports", ":(exclude)benchmarks/results")
STAMP_RE = re.compile(r"^_Produced by `(?P<command>[^`]*)` with handkit (?P<version>\S+) at commit "
                      r"(?P<commit>\S+); report format (?P<format>\d+)\._$", re.MULTILINE)


def code_commit() -> str:
    """The short git commit of the checkout handkit runs from, ``-dirty`` when tracked files outside
    ``reports/`` and ``benchmarks/results/`` (the code, configs, benchmark scripts) differ from it; ``unknown`` outside a git checkout
    (an installed wheel)."""
    root = Path(handkit.__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *OUTPUTS],
                               cwd=root, capture_output=True, text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("-dirty" if dirty else "") if head else "unknown"


def invoked_command() -> str:
    """This process's command line as a user types it: a console script by its name
    (``handkit-report ...``), a script as ``python <path relative to the working folder> ...``."""
    program = sys.argv[0] if sys.argv and sys.argv[0] else "python"
    if program.endswith(".py"):
        try:
            rel = os.path.relpath(program)
        except ValueError:  # another drive (Windows)
            rel = program
        return shlex.join(["python", rel, *sys.argv[1:]])
    return shlex.join([os.path.basename(program), *sys.argv[1:]])


def stamp_line(command: str | None = None) -> str:
    """The stamp for a report written now by ``command`` (default: this process's command line)."""
    return (f"_Produced by `{command or invoked_command()}` with handkit {handkit.__version__} at commit "
            f"{code_commit()}; report format {REPORT_FORMAT}._")


def read_stamp(text: str) -> dict[str, str | int] | None:
    """The last stamp in a report's text (command, version, commit, format), or None."""
    found = list(STAMP_RE.finditer(text))
    if not found:
        return None
    stamp = found[-1].groupdict()
    return {**stamp, "format": int(stamp["format"])}
