"""HandClasNet inference speed at batch 1 on the CPU (paper B Table VI's frames/s column).

Run: ``python benchmarks/bench_gesture_speed.py [--repeats 30] [--paper-repeats 10]``. For the RGB,
depth and two-stream models at the CPU preset (TinyNet-E streams, 64 px) and the paper size
(EfficientNet-B5 streams, 112 px), random weights, times the network (fused ``log_prob``) on eager
fp32, eager channels_last, bf16 autocast (where the CPU has native bf16) and ONNX Runtime (the
``handkit-export`` graph, CPU EP, all optimisations), interleaved round by round so that every
path sees the same background load; then the whole per-hand step of
:class:`handkit.capture.classifier.GestureClassifier` (gesture crop + network) on a 480x640
RGB-D frame for the two-stream model. Writes ``reports/gesture_speed.md``. The crop step is not
part of the paper's figure, and the paper's frames/s are on 2x TITAN RTX GPUs.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # read by OpenMP when torch loads

import argparse
import copy
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.*

from benchmarks.machine import machine_line
from benchmarks.timing import ort_session_options, time_interleaved
from handkit.capture.classifier import GestureClassifier
from handkit.checkpoints import model_from_config
from handkit.config import cpu_has_native_bf16
from handkit.export import export_classifier_onnx
from handkit.hand.gestures import class_set
from handkit.reports.stamp import stamp_line

REPORTS = Path(__file__).resolve().parents[1] / "reports"
EXPERIMENTS = {"RGB-EfficientNet": "cls_rgb", "Depth-EfficientNet": "cls_depth", "HandClasNet": "cls_handclasnet"}
SIZES = {"cpu preset": "cpu", "paper": "paper"}


def session(model: torch.nn.Module, folder: Path, threads: int) -> ort.InferenceSession:
    path = export_classifier_onnx(model, folder / f"{'_'.join(model.streams)}.onnx",
                                  class_set("synth_presets").labels, 5.0, 200.0, force=True)
    return ort.InferenceSession(str(path), ort_session_options(threads), providers=["CPUExecutionProvider"])


def runners(model: torch.nn.Module, folder: Path, threads: int) -> list[tuple[str, Callable[[], object] | None]]:
    s = model.input_size
    gen = torch.Generator().manual_seed(0)
    x = {"rgb": torch.randn(1, 3, s, s, generator=gen), "depth": torch.randn(1, 1, s, s, generator=gen)}
    x = {k: v for k, v in x.items() if k in model.streams}
    cl = copy.deepcopy(model).to(memory_format=torch.channels_last)
    x_cl = {k: v.contiguous(memory_format=torch.channels_last) for k, v in x.items()}

    def bf16() -> object:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return cl(x_cl)

    sess = session(model, folder, threads)
    feed = {k: v.numpy() for k, v in x.items()}
    return [("eager fp32", lambda: model(x)), ("eager channels_last", lambda: cl(x_cl)),
            ("bf16 autocast, channels_last", bf16 if cpu_has_native_bf16() else None),
            ("ONNX Runtime", lambda: sess.run(["log_prob"], feed))]


def frame_step(model: torch.nn.Module, sess_path: Path | None) -> Callable[[], object]:
    """One 480x640 RGB-D frame with two hand boxes through GestureClassifier.classify (crop + network)."""
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    depth = np.full((480, 640), 1500, np.uint16)
    depth[200:320, 100:220] = 600
    depth[180:300, 400:520] = 650
    boxes = np.array([[100.0, 200.0, 220.0, 320.0], [400.0, 180.0, 520.0, 300.0]])
    clf = GestureClassifier(model, class_set("synth_presets").labels, model.input_size, 5.0, 200.0, model.streams,
                            "benchmark")
    return lambda: clf.classify(rgb, depth, boxes)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30, help="timed calls per path at the CPU preset")
    ap.add_argument("--paper-repeats", type=int, default=10, help="timed calls per path at the paper size")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    torch.set_num_threads(args.threads)
    load_start, start = os.getloadavg(), time.perf_counter()
    rows = []  # (size, model, params M, path, median ms)
    with tempfile.TemporaryDirectory() as tmp:
        for label, preset in SIZES.items():
            repeats = args.paper_repeats if preset == "paper" else args.repeats
            for name, experiment in EXPERIMENTS.items():
                torch.manual_seed(0)
                model = model_from_config([f"experiment={experiment}", f"preset={preset}"]).eval()
                run = runners(model, Path(tmp), args.threads)
                if name == "HandClasNet":
                    run.append(("gesture crop x2 hands + eager fp32 (GestureClassifier)", frame_step(model, None)))
                calls = [fn for _, fn in run if fn is not None]
                timed = iter(time_interleaved(calls, 2, repeats))
                params = sum(p.numel() for p in model.parameters()) / 1e6
                for path, fn in run:
                    ms = float(np.median(next(timed))) * 1000 if fn is not None else None
                    rows.append((f"{label} {model.input_size} px", name, model.nets[model.streams[0]].default_cfg
                                 .get("architecture", "?"), params, path, ms))
                    print(rows[-1], flush=True)
    write_report(rows, args, load_start, os.getloadavg(), time.perf_counter() - start)


def write_report(rows, args, load_start, load_end, total_s) -> None:
    lines = [
        "# HandClasNet inference speed (CPU, batch 1)",
        "",
        (f"`python benchmarks/bench_gesture_speed.py --repeats {args.repeats} --paper-repeats {args.paper_repeats}`: "
         f"{args.threads} threads (torch and ONNX Runtime intra-op; OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}), "
         "random weights, one hand per call (the network only: fused log-probabilities of every stream), median "
         "of the timed calls after 2 warm-up calls, all paths of a model interleaved round by round. The last "
         "row of each HandClasNet block is the whole per-frame step for two hands (two gesture crops from a "
         "480x640 RGB-D frame, one batched forward). Paper B Table VI: RGB-EfficientNet 681, "
         "Depth-EfficientNet 681, HandClasNet 603 frames/s on 2x TITAN RTX GPUs (not comparable with a CPU)."),
        "",
        "| size | model | backbone | params (M) | path | ms / call | calls / s |",
        "|---|---|---|---|---|---|---|",
    ]
    for size, name, backbone, params, path, ms in rows:
        cell = ("skipped: no native bf16", "") if ms is None else (f"{ms:.2f}", f"{1000 / ms:.0f}")
        lines.append(f"| {size} | {name} | {backbone} | {params:.1f} | {path} | {cell[0]} | {cell[1]} |")
    fmt = ", ".join
    lines += ["", (f"Load average at start {fmt(f'{x:.2f}' for x in load_start)}, at end "
                   f"{fmt(f'{x:.2f}' for x in load_end)}; {total_s:.0f} s in all."), "", machine_line(), ""]
    REPORTS.mkdir(exist_ok=True)
    out = REPORTS / "gesture_speed.md"
    tmp = out.with_suffix(".md.tmp")
    tmp.write_text("\n".join([*lines, "", stamp_line(), ""]))
    os.replace(tmp, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
