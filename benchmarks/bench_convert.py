"""Conversion throughput: records/s of ``handkit-data convert freihand`` on a generated fixture in
FreiHAND's published layout (default 2500 samples x 4 image versions = 10 000 records).

Run: ``python benchmarks/bench_convert.py [--samples 2500]``; writes ``reports/convert_speed.md``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.machine

from benchmarks.machine import machine_line
from data_tools.convert import create_converter, run_conversion
from data_tools.fixtures.freihand import make_freihand
from handkit.reports.stamp import stamp_line

REPORTS = Path(__file__).resolve().parents[1] / "reports"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2500)
    ap.add_argument("--shard-size", type=int, default=1000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        src = make_freihand(Path(tmp) / "FreiHAND_pub_v2", n=args.samples, all_versions=True)
        start = time.perf_counter()
        summary = run_conversion(create_converter("freihand"), src, Path(tmp) / "out", shard_size=args.shard_size, progress=False)
        seconds = time.perf_counter() - start
    n = summary.written
    lines = [
        "# Conversion throughput",
        "",
        (f"`python benchmarks/bench_convert.py --samples {args.samples}`: FreiHAND layout, {n} records "
        f"({args.samples} annotations x 4 image versions), shards of {args.shard_size}, JSON parsing, "
        "image headers, Parquet shards, merge and atomic rename included."),
        "",
        "| converter | records | seconds | records/s |",
        "| --- | ---: | ---: | ---: |",
        f"| freihand | {n} | {seconds:.2f} | {n / seconds:,.0f} |",
        "",
        machine_line(),
        "",
    ]
    REPORTS.mkdir(exist_ok=True)
    (REPORTS / "convert_speed.md").write_text("\n".join([*lines, "", stamp_line(), ""]))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
