"""``handkit-report KIND RUN_DIR... --out reports/``: comparison tables from runs' metrics files.

    handkit-report ablation runs/demo_pose3d --out reports/

A metrics file that cannot be used (unreadable, truncated, not a handkit record, another task) is
skipped with a warning and counted in the table's notes; errors (a missing input, no usable run,
runs scored under different protocols, a refused output) print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console

from handkit.outputs import check_not_input, exit_cleanly_on_sigterm
from handkit.reports.registry import REPORTS, report_builder


def _run_folders(runs: list[str]) -> list[Path]:
    """The run folders named on the command line (a metrics file stands for the folder holding it)."""
    return [p.parent if p.is_file() else p for p in map(Path, runs)]


def main(argv: list[str] | None = None) -> int:
    exit_cleanly_on_sigterm()
    parser = argparse.ArgumentParser(prog="handkit-report", description=__doc__.splitlines()[0])
    parser.add_argument("kind", choices=sorted(REPORTS), help="which table to build")
    parser.add_argument("runs", nargs="+", help="run folders, sweep folders or metrics.json files")
    parser.add_argument("--out", default="reports", help="output folder (default: reports/)")
    parser.add_argument("--stage", default="test", help="metrics stage to report (test or val)")
    parser.add_argument("--mix-benchmarks", action="store_true",
                        help="teleop: allow runs with different fixed benchmark settings in one table")
    parser.add_argument("--force", action="store_true",
                        help="overwrite report files in --out that no handkit tool wrote")
    args = parser.parse_args(argv)
    # teleop runs have no stages (one simulated run each); the learned tasks' tables report one stage
    options = {"mix_benchmarks": args.mix_benchmarks} if args.kind == "teleop" else {"stage": args.stage}
    try:
        check_not_input(Path(args.out).expanduser().resolve(), _run_folders(args.runs), folder=False)
        from handkit.reports.tables import collect_runs  # pandas / matplotlib: after the arguments parse

        paths = report_builder(args.kind)(collect_runs(args.runs), Path(args.out), force=args.force, **options)
    except (OSError, ValueError) as e:  # OutputError is a ValueError; messages name the file
        message = "error: " + " ".join(str(e).splitlines())
        Console(stderr=True).print(message, style="red", markup=False, highlight=False, soft_wrap=True)
        return 2
    for p in paths:
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
