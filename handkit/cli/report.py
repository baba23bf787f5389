"""``handkit-report KIND RUN_DIR... --out reports/``: comparison tables from runs' metrics files.

    handkit-report ablation runs/demo_pose3d --out reports/
"""

from __future__ import annotations

import argparse
from pathlib import Path

from handkit.reports.registry import REPORTS
from handkit.reports.tables import collect_runs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="handkit-report", description=__doc__.splitlines()[0])
    parser.add_argument("kind", choices=sorted(REPORTS), help="which table to build")
    parser.add_argument("runs", nargs="+", help="run folders, sweep folders or metrics.json files")
    parser.add_argument("--out", default="reports", help="output folder (default: reports/)")
    parser.add_argument("--stage", default="test", help="metrics stage to report (test or val)")
    parser.add_argument("--mix-benchmarks", action="store_true",
                        help="teleop: allow runs with different fixed benchmark settings in one table")
    args = parser.parse_args(argv)
    # teleop runs have no stages (one simulated run each); the learned tasks' tables report one stage
    options = {"mix_benchmarks": args.mix_benchmarks} if args.kind == "teleop" else {"stage": args.stage}
    paths = REPORTS[args.kind](collect_runs(args.runs), Path(args.out), **options)
    for p in paths:
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
