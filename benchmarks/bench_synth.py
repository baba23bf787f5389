"""Synthetic generator speed on one core, and preview grids of what it writes.

Run: ``python benchmarks/bench_synth.py [--n 300] [--size 256] [--no-preview]``. Writes
``reports/synth_speed.md`` (frames/s of ``generate_dataset`` incl. PNG writing, and of rendering
alone, for crops and scenes) and ``reports/synth_preview_{crops,scenes}.png`` (4x4 samples read
back from a written dataset through ``handkit-data preview``'s renderer).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.*

from benchmarks.machine import machine_line
from data_tools.preview import write_preview
from handkit.data.synth import generate_dataset, render_sample
from handkit.reports.stamp import stamp_line

REPORTS = Path(__file__).resolve().parents[1] / "reports"
RESULTS = Path(__file__).resolve().parent / "results"  # machine-readable, read by benchmarks/perf_report.py


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="frames per measurement")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--no-preview", action="store_true")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    REPORTS.mkdir(exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("crops", "scenes"):
            generate_dataset(Path(tmp) / "warm", 5, kind=kind, image_size=args.size, progress=False)
            t, c = time.perf_counter(), time.process_time()
            out = generate_dataset(
                Path(tmp) / kind, args.n, seed=0, kind=kind, image_size=args.size, progress=False
            )
            total = (args.n / (time.perf_counter() - t), args.n / (time.process_time() - c))
            t, c = time.perf_counter(), time.process_time()
            for i in range(args.n):
                render_sample(1, i, kind, args.size)
            render = (args.n / (time.perf_counter() - t), args.n / (time.process_time() - c))
            rows.append((kind, *total, *render))
            print(
                f"{kind}: generate+write {total[0]:.1f} frames/s wall ({total[1]:.1f} CPU), "
                f"render only {render[0]:.1f} wall ({render[1]:.1f} CPU)"
            )
            if not args.no_preview:
                write_preview(out, REPORTS / f"synth_preview_{kind}.png", n=16, cols=4, size=256)
    lines = [
        "# Synthetic generator speed",
        "",
        (
            f"`python benchmarks/bench_synth.py --n {args.n} --size {args.size}`: {args.n} frames of "
            f"{args.size}x{args.size} per row, one core (OMP/BLAS/OpenCV/torch threads = 1)."
        ),
        (
            "*generate + write* is `generate_dataset` end to end (render, RGB + uint16 depth + mask PNGs at "
            "zlib level 1, Parquet tables); *render only* excludes all file output."
        ),
        "",
        "*wall* = frames / elapsed time; *CPU* = frames / process CPU time (less sensitive to other load).",
        "",
        "| kind | generate + write, wall | generate + write, CPU | render only, wall | render only, CPU |",
        "| --- | ---: | ---: | ---: | ---: |",
        *[f"| {k} | {a:.1f} | {b:.1f} | {c:.1f} | {d:.1f} |" for k, a, b, c, d in rows],
        "",
        f"{machine_line()} numpy {np.__version__}, OpenCV {cv2.__version__}.",
        "",
    ]
    (REPORTS / "synth_speed.md").write_text("\n".join([*lines, "", stamp_line(), ""]))
    print(f"wrote {REPORTS / 'synth_speed.md'}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "synth.json").write_text(json.dumps({
        "command": f"python benchmarks/bench_synth.py --n {args.n} --size {args.size}", "size": args.size,
        "goal_fps": 100.0, "machine": machine_line(),
        "kinds": {k: {"write_wall": a, "write_cpu": b, "render_wall": c, "render_cpu": d} for k, a, b, c, d in rows},
    }, indent=1))


if __name__ == "__main__":
    main()
