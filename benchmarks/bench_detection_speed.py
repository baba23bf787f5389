"""Detector inference speed at batch 1 on the CPU: frames/s and achieved GFLOP/s per execution path.

Run: ``python benchmarks/bench_detection_speed.py [--repeats 30] [--paper-repeats 5]``. For each
detector (CenterNet, HandDetNet, DuHandLocNet) at the CPU preset (128 px, DLA-34 width 0.25) and
the paper size (512 px, full width), times the network *plus its max-pool peak decoding*
(:class:`handkit.export.DetectorWithDecoding`, top 100) on every path: eager fp32, eager
channels_last, bf16 autocast (where the CPU has native bf16), ``torch.compile`` (inductor; fp32
and under bf16 autocast) and ONNX Runtime (CPU EP, all graph optimisations). FLOPs come from
``FlopCounterMode``; the practical peak is a large fp32 / bf16 matmul timed in the same
interleaved rounds, on the same threads. Writes ``reports/detection_speed.md``.

Threads sleep at barriers instead of spinning (``OMP_WAIT_POLICY=PASSIVE`` for torch's OpenMP, no
intra-op spinning in ONNX Runtime): on cores shared with other jobs, spinning threads stall each
other (eager CenterNet at 128 px went from ~30 ms to ~2 s a frame). Run with
``OMP_WAIT_POLICY=ACTIVE`` to spin in both, on an otherwise idle machine.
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
from benchmarks.timing import count_flops, matmul_runners, ort_session_options, time_interleaved
from handkit.checkpoints import model_from_config
from handkit.config import cpu_has_native_bf16
from handkit.export import DetectorWithDecoding, export_onnx
from handkit.reports.stamp import stamp_line

REPORTS = Path(__file__).resolve().parents[1] / "reports"
DETECTORS = ("centernet", "handdetnet", "duhandlocnet")
#: size label -> the Hydra preset whose model config is timed
SIZES = {"cpu preset 128": "cpu", "paper 512": "paper"}
TOP_K = 100


def onnx_session(wrapper: DetectorWithDecoding, size: int, folder: Path,
                 threads: int) -> ort.InferenceSession:
    """ONNX Runtime session (CPU EP, all graph optimisations, ``threads`` intra-op) of the export."""
    path = export_onnx(wrapper.detector, folder / "model.onnx", size, TOP_K)
    return ort.InferenceSession(str(path), ort_session_options(threads), providers=["CPUExecutionProvider"])


def path_runners(wrapper: DetectorWithDecoding, size: int, threads: int, compile_ok: bool,
                 folder: Path) -> list[tuple[str, Callable[[], object] | None, str]]:
    """(path, a call running one frame through it or None when skipped, note) for every path."""
    images = torch.randn(1, 3, size, size, generator=torch.Generator().manual_seed(0))
    images_cl = images.contiguous(memory_format=torch.channels_last)
    channels_last = copy.deepcopy(wrapper).to(memory_format=torch.channels_last)

    def bf16() -> object:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return channels_last(images_cl)

    runners: list[tuple[str, Callable[[], object] | None, str]] = [
        ("eager fp32", lambda: wrapper(images), ""),
        ("eager channels_last", lambda: channels_last(images_cl), ""),
        ("bf16 autocast, channels_last", bf16, "") if cpu_has_native_bf16()
        else ("bf16 autocast, channels_last", None, "skipped: no native bf16 on this CPU"),
    ]
    if compile_ok:
        compiled = torch.compile(channels_last)

        def compiled_bf16() -> object:
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return compiled(images_cl)

        compiled_runners = [("torch.compile, channels_last", lambda: compiled(images_cl))]
        if cpu_has_native_bf16():  # a second graph: dynamo guards on the autocast state
            compiled_runners.append(("torch.compile + bf16 autocast, channels_last", compiled_bf16))
        for path, fn in compiled_runners:
            start = time.perf_counter()
            with torch.inference_mode():
                fn()
            runners.append((path, fn, f"compile {time.perf_counter() - start:.0f} s"))
    else:
        runners.append(("torch.compile, channels_last", None, "not timed: see --compile-sizes"))
    session = onnx_session(wrapper, size, folder, threads)
    feed = {session.get_inputs()[0].name: images.numpy()}
    runners.append(("ONNX Runtime", lambda: session.run(None, feed), ""))
    return runners


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30, help="timed frames per path at the CPU preset size")
    ap.add_argument("--paper-repeats", type=int, default=5, help="timed frames per path at 512 px")
    ap.add_argument("--warmup", type=int, default=3, help="untimed frames per path at the CPU preset size")
    ap.add_argument("--paper-warmup", type=int, default=1, help="untimed frames per path at 512 px")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES), help="sizes to time")
    ap.add_argument("--compile-sizes", nargs="*", default=list(SIZES), choices=list(SIZES),
                    help="sizes at which torch.compile is timed (a cold compile takes over a minute per "
                         "model on 2 cores; pass none to skip)")
    ap.add_argument("--matmul-n", type=int, default=2048)
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    torch.set_num_threads(args.threads)
    REPORTS.mkdir(exist_ok=True)
    load_start = os.getloadavg()
    start = time.perf_counter()
    matmuls = [(f"matmul {key} {args.matmul_n}x{args.matmul_n} (peak)", fn, flops)
               for key, fn, flops in matmul_runners(args.matmul_n)]
    rows = []  # (size label, detector, params or None, FLOPs, path, seconds or None, note)
    with tempfile.TemporaryDirectory() as tmp:
        for label in args.sizes:
            preset = SIZES[label]
            paper = preset == "paper"
            repeats = args.paper_repeats if paper else args.repeats
            warmup = args.paper_warmup if paper else args.warmup
            for name in DETECTORS:
                torch.manual_seed(0)
                model = model_from_config([f"experiment=det_{name}", f"preset={preset}"]).eval()
                size = model.input_size
                wrapper = DetectorWithDecoding(model, TOP_K).eval()
                flops = count_flops(wrapper, torch.zeros(1, 3, size, size))
                # inference parameters: HandDetNet's training-only corner head excluded
                params = sum(p.numel() for n, p in model.named_parameters()
                             if not n.startswith("corner_head"))
                runners = path_runners(wrapper, size, args.threads, label in args.compile_sizes, Path(tmp))
                calls = [fn for _, fn, _ in runners if fn is not None] + [fn for _, fn, _ in matmuls]
                timed = time_interleaved(calls, warmup, repeats)
                for path, fn, note in runners:
                    times = timed.pop(0) if fn is not None else None
                    rows.append((label, name, params, flops, path, times, note))
                    if times is not None:
                        print(f"{label} {name} {path}: {1 / np.median(times):.2f} frames/s "
                              f"({flops / np.median(times) / 1e9:.1f} GFLOP/s) {note}", flush=True)
                for path, _, mm_flops in matmuls:
                    rows.append((label, name, None, mm_flops, path, timed.pop(0), ""))
                    print(f"{label} {name} {path}: {mm_flops / np.median(rows[-1][5]) / 1e9:.1f} GFLOP/s")
                torch._dynamo.reset()
    write_report(rows, args, load_start, os.getloadavg(), time.perf_counter() - start)


def write_report(rows, args, load_start, load_end, total_s) -> None:
    def fmt_load(load):
        return ", ".join(f"{x:.2f}" for x in load)

    lines = [
        "# Detector inference speed (CPU, batch 1)",
        "",
        (f"`python benchmarks/bench_detection_speed.py --repeats {args.repeats} --paper-repeats "
         f"{args.paper_repeats} --warmup {args.warmup} --paper-warmup {args.paper_warmup}`: {args.threads} "
         f"threads (torch intra-op threads and ONNX Runtime intra-op threads; OMP_WAIT_POLICY="
         f"{os.environ['OMP_WAIT_POLICY']}, ONNX Runtime spinning the same), random weights, one "
         f"1x3xHxW image, top-{TOP_K} max-pool peak decoding inside the timed region on every path. After "
         f"warm-up the paths of one model are timed in interleaved rounds (one frame per path per round), so "
         f"they share the background load; median, p90 and best over the timed frames; frames/s = "
         f"1 / median."),
        "",
        (f"Practical peak: a {args.matmul_n}x{args.matmul_n} matmul (fp32, and bf16 where native), timed "
         "in the same interleaved rounds as each model's paths, on the same threads (the *matmul* rows). "
         "*% peak* compares each path with its block's fp32 matmul (bf16 paths with the bf16 one). "
         "GFLOP/s = FLOPs (`FlopCounterMode`, 2 per multiply-add, decoding included) / median latency. "
         "torch.compile's *compile* time is that of the first call and depends on torch's on-disk "
         "inductor cache (a cold compile of CenterNet at 128 px took 84 s on this machine)."),
        "",
        ("Sizes: *cpu preset 128* = `preset=cpu` (128x128, DLA-34 width 0.25, 32-channel heads; "
         "DuHandLocNet's body net ResNet-18 width 0.25, 32 deconv filters); *paper 512* = the paper models "
         "(512x512, DLA-34 full width, 256-channel heads; body net ResNet-50, 256 filters). HandDetNet's "
         "corner head is not run at inference, so it times as CenterNet. For scale, paper B reports "
         "CenterNet 94 and HandDetNet 92 frames/s on 2x TITAN RTX GPUs (SPEC §7, table B-III)."),
        "",
        ("| size | detector | params (M) | GFLOPs | path | frames/s | median ms | p90 ms | best ms | GFLOP/s "
         "| % peak | note |"),
        "| --- | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    peaks = {}  # (size, detector, dtype) -> matmul GFLOP/s
    for label, name, params, flops, path, times, _ in rows:
        if params is None:
            peaks[label, name, "bf16" if "bf16" in path else "fp32"] = flops / np.median(times) / 1e9
    for label, name, params, flops, path, times, note in rows:
        params_m = "–" if params is None else f"{params / 1e6:.2f}"
        if times is None:
            lines.append(f"| {label} | {name} | {params_m} | {flops / 1e9:.2f} | {path} "
                         f"| – | – | – | – | – | – | {note} |")
            continue
        median, p90 = np.median(times), np.percentile(times, 90)
        gflops = flops / median / 1e9
        fps = "–" if params is None else f"{1 / median:.2f}"
        peak = peaks[label, name, "bf16" if "bf16" in path else "fp32"]
        lines.append(
            f"| {label} | {name} | {params_m} | {flops / 1e9:.2f} | {path} | {fps} | "
            f"{median * 1e3:.1f} | {p90 * 1e3:.1f} | {times.min() * 1e3:.1f} | {gflops:.1f} | "
            f"{100 * gflops / peak:.0f} | {note} |"
        )
    lines += [
        "",
        "Fastest path per detector and size (by median), against eager fp32:",
        "",
        "| size | detector | eager fp32 frames/s | fastest path | frames/s | speed-up |",
        "| --- | --- | ---: | --- | ---: | ---: |",
    ]
    timed = [r for r in rows if r[5] is not None and r[2] is not None]
    for label, name in dict.fromkeys((r[0], r[1]) for r in timed):
        fps = {r[4]: 1 / np.median(r[5]) for r in timed if r[:2] == (label, name)}
        best = max(fps, key=fps.get)
        lines.append(f"| {label} | {name} | {fps['eager fp32']:.2f} | {best} | {fps[best]:.2f} | "
                     f"{fps[best] / fps['eager fp32']:.1f}x |")
    lines += [
        "",
        (f"Load average (1, 5, 15 min) at the start {fmt_load(load_start)}, at the end "
         f"{fmt_load(load_end)} (other jobs shared these cores); total run {total_s:.0f} s."),
        "",
        f"{machine_line()} torch {torch.__version__}, onnxruntime {ort.__version__}.",
        "",
    ]
    out = REPORTS / "detection_speed.md"
    out.write_text("\n".join([*lines, "", stamp_line(), ""]))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
