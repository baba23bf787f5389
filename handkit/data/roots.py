"""Where a run's dataset is: the check of ``data.root`` that runs before anything is built (plain
paths, no heavy imports), shared by the DataModules and the command-line pre-flight."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def check_dataset_root(root: str | Path, synth: dict[str, Any] | None) -> bool:
    """True when ``root`` must be generated from ``synth`` (absent or empty folder), False when it
    holds a dataset (``manifest.json``); FileNotFoundError / FileExistsError naming ``data.root``
    otherwise (no dataset and nothing to generate, or a non-dataset folder that generation would
    write into)."""
    root = Path(root)
    if (root / "manifest.json").is_file():
        return False
    if not synth:
        what = "the folder exists but" if root.exists() else "no such folder, so it"
        raise FileNotFoundError(f"data.root={root}: not a handkit dataset ({what} holds no manifest.json); point "
                                "data.root at a dataset folder (handkit-data convert / synth write one)")
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise FileExistsError(f"data.root={root}: exists but is not a handkit dataset (no manifest.json); synthetic "
                              "data is generated only into an absent or empty folder, so nothing was written; "
                              "move it away or set data.root elsewhere")
    return True
