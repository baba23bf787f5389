"""Synthetic generator speed on one core, and preview grids of what it writes.

Run: ``python benchmarks/bench_synth.py [--n 300] [--size 256] [--no-preview]``. Writes
``reports/synth_speed.md`` (frames/s of ``generate_dataset`` incl. PNG writing, and of rendering
alone, for crops and scenes) and ``reports/synth_preview_{crops,scenes}.png`` (4x4 samples read
back from a written dataset, with box, side/gesture label and the 2D skeleton).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import platform
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from handkit.data import schema
from handkit.data.synth import generate_dataset, render_sample
from handkit.skeleton import BODY_BONES, HAND_BONES

REPORTS = Path(__file__).resolve().parents[1] / "reports"
SIDE_COLORS = {"left": (0, 0, 255), "right": (255, 128, 0), "unknown": (200, 200, 200)}  # BGR


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def draw_sample(ds: schema.HandDataset, row: int) -> np.ndarray:
    """BGR image of samples row ``row`` with its hands' boxes, labels, skeletons and body keypoints."""
    sid = ds.samples.column("sample_id")[row].as_py()
    img = cv2.imread(str(ds.resolve(ds.samples.column("image_path")[row].as_py())), cv2.IMREAD_COLOR)
    small = img.shape[0] < 200 or ds.bodies is not None
    ids = ds.instances.column("sample_id").to_pylist()
    kp2d, state, boxes = (ds.array("instances", c) for c in ("kp2d", "kp2d_state", "bbox_xyxy"))
    if ds.bodies is not None:
        for b in ds.bodies.to_pylist():
            if b["sample_id"] != sid:
                continue
            p = np.asarray(b["kp2d"]).reshape(-1, 2)
            for i, j in BODY_BONES:
                cv2.line(
                    img,
                    tuple(np.rint(p[i]).astype(int)),
                    tuple(np.rint(p[j]).astype(int)),
                    (255, 255, 255),
                    1,
                    cv2.LINE_AA,
                )
    for k in [k for k, s in enumerate(ids) if s == sid]:
        side = ds.instances.column("hand_side")[k].as_py()
        gesture = ds.instances.column("gesture")[k].as_py()
        col = SIDE_COLORS[side]
        x0, y0, x1, y1 = boxes[k]
        cv2.rectangle(img, (int(x0), int(y0)), (int(np.ceil(x1)), int(np.ceil(y1))), col, 1)
        p = np.rint(kp2d[k]).astype(int)
        for i, j in HAND_BONES:
            cv2.line(img, tuple(p[i]), tuple(p[j]), (0, 255, 0), 1, cv2.LINE_AA)
        for j in range(21):
            cv2.circle(
                img, tuple(p[j]), 1 if small else 2, (0, 255, 255) if state[k, j] == 2 else (0, 0, 0), -1
            )
        cv2.putText(
            img,
            f"{side[0].upper()} {gesture}",
            (int(x0), max(int(y0) - 3, 9)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35 if small else 0.45,
            col,
            1,
            cv2.LINE_AA,
        )
    return img


def preview(ds: schema.HandDataset, path: Path, grid: int = 4) -> None:
    """Write a grid x grid mosaic of the first samples of ``ds``."""
    tiles = [draw_sample(ds, i) for i in range(min(grid * grid, ds.samples.num_rows))]
    tiles += [np.zeros_like(tiles[0])] * (grid * grid - len(tiles))
    rows = [np.concatenate(tiles[r * grid : (r + 1) * grid], 1) for r in range(grid)]
    cv2.imwrite(str(path), np.concatenate(rows, 0), [cv2.IMWRITE_PNG_COMPRESSION, 6])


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
                preview(schema.read_dataset(out), REPORTS / f"synth_preview_{kind}.png")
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
        f"Load average during the run (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}.",
        (
            f"Machine: {_cpu_name()}, {os.cpu_count()} logical CPUs; {platform.platform()}; Python "
            f"{platform.python_version()}, numpy {np.__version__}, OpenCV {cv2.__version__}."
        ),
        "",
    ]
    (REPORTS / "synth_speed.md").write_text("\n".join(lines))
    print(f"wrote {REPORTS / 'synth_speed.md'}")


if __name__ == "__main__":
    main()
