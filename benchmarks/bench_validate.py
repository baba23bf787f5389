"""``handkit-data validate`` speed: hands checked per second on a generated dataset.

Run: ``python benchmarks/bench_validate.py [--samples 25000] [--per-sample 4] [--files 3000]``;
writes ``reports/validate_speed.md``. The dataset holds projected hands with one bad reprojection
(no image files, so the file check is off). ``--files N`` also times the file check, header mode
and ``deep=True``, on N generated 128 px synthetic crops (3 PNGs each; 0 skips it).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.* and data_tools.*

from benchmarks.machine import machine_line
from data_tools.fixtures.projected_hands import many_hands_dataset
from handkit.data.synth import generate_dataset
from handkit.data.validate import validate_dataset
from handkit.reports.stamp import stamp_line

REPORTS = Path(__file__).resolve().parents[1] / "reports"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=25_000)
    ap.add_argument("--per-sample", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--files", type=int, default=3000, help="synthetic crops for the file check (0: skip)")
    args = ap.parse_args()
    n = args.samples * args.per_sample
    with tempfile.TemporaryDirectory() as tmp:
        root, bad = many_hands_dataset(Path(tmp) / "big", args.samples, args.per_sample, bad_index=777)
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            violations = validate_dataset(root, check_files=False)
            times.append(time.perf_counter() - start)
        assert [(v.sample_id, v.instance_id, v.column) for v in violations] == [bad]
        file_rows = []
        if args.files:
            crops = generate_dataset(Path(tmp) / "crops", n=args.files, kind="crops", image_size=128, progress=False)
            for label, deep in (("header", False), ("deep", True)):
                file_times = []
                for _ in range(args.repeats):
                    start = time.perf_counter()
                    assert validate_dataset(crops, deep=deep) == []
                    file_times.append(time.perf_counter() - start)
                files = 3 * args.files
                file_rows.append(f"| {label} | {files} | {min(file_times):.2f} | {files / min(file_times):,.0f} |")
    best = min(times)
    lines = [
        "# `handkit-data validate` speed",
        "",
        (f"`python benchmarks/bench_validate.py --samples {args.samples} --per-sample {args.per_sample} --files {args.files}`: "
        f"{n} hands in {args.samples} samples, all checks but the file check, best of {args.repeats}."),
        "",
        "| hands | seconds | hands/s |",
        "| ---: | ---: | ---: |",
        f"| {n} | {best:.2f} | {n / best:,.0f} |",
        "",
    ]
    if file_rows:
        lines += [
            (f"File check on {args.files} synthetic 128 px crops (RGB, uint16 depth, mask PNG each; page cache "
             f"warm; whole validate_dataset call), best of {args.repeats}:"),
            "",
            "| mode | files | seconds | files/s |",
            "| --- | ---: | ---: | ---: |",
            *file_rows,
            "",
        ]
    lines += [
        machine_line(),
        "",
    ]
    REPORTS.mkdir(exist_ok=True)
    (REPORTS / "validate_speed.md").write_text("\n".join([*lines, "", stamp_line(), ""]))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
