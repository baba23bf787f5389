"""The machine line every benchmark report ends with (CPU, cores, OS, Python, load)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine_line() -> str:
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (
        f"Machine: {cpu_name()}, {os.cpu_count()} logical CPUs; {platform.platform()}; "
        f"Python {platform.python_version()}; load average (1, 5, 15 min) {load}."
    )
