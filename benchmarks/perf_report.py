"""``reports/perf.md`` from the benchmarks' machine-readable results (``benchmarks/results/*.json``).

Run: ``python benchmarks/perf_report.py`` after ``bench_models.py``, ``bench_capture.py``,
``bench_teleop.py`` and ``bench_synth.py`` (``make bench`` runs them all, then this). Every number
is the benchmark's; this script only lays them out against the performance goals and says, per
miss, where the time went (the profiled top operators of ours and of the reference).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from handkit.reports.stamp import stamp_line

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
OUT = ROOT / "reports" / "perf.md"
RATIO_GOAL = 0.95
SPEEDUP_GOAL = 3.0
ACCURACY_GOAL_POINTS = 0.5


def load(name: str) -> dict | None:
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def yes_no(ok: bool) -> str:
    return "yes" if ok else "**no**"


def top_ops_line(ops: dict[str, float], k: int = 4) -> str:
    return ", ".join(f"{name.removeprefix('aten::')} {ms:.0f}" for name, ms in list(ops.items())[:k])


def models_section(models: dict) -> list[str]:
    rows = models["inference"]
    lines = [
        "## Networks at paper size against a plain reference, per path",
        "",
        (f"`{models['command'].strip()}`: batch 1, {models['threads']} threads, `inference_mode`, "
         f"OMP_WAIT_POLICY={models['omp_wait_policy']}; ours and the reference timed in interleaved rounds on each "
         f"path ({models['warmup']} warm-up, {models['repeats']} timed calls each; medians), with a 2048² matmul in "
         "every round as the practical peak. The reference models are defined in `benchmarks/bench_models.py` "
         "(plain PyTorch / timm, nothing from handkit). *speed per FLOP* = (our FLOPs / our time) / (reference "
         f"FLOPs / reference time), goal ≥ {RATIO_GOAL}. Paths: *eager fp32* = the module as built; "
         "*channels_last* = fp32 NHWC; *bf16* = weights cast once to bf16, NHWC; *ONNX Runtime* = the "
         "TorchScript-based export, CPU EP, all graph optimisations. Both models' torch paths go through "
         "`handkit.inference.InferencePath` (conv-BN pairs folded, weights cast once), so each pair differs only "
         "in its network. "
         "*% peak* = our GFLOP/s against the fp32 matmul (bf16 path: the bf16 matmul)."),
        "",
        ("| network | input | params M (ours / ref) | GFLOPs (ours / ref) | path | ours ms | reference ms "
        "| speed per FLOP | ≥ 0.95 | % peak |"),
        "| --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | --- | ---: |",
    ]
    for r in rows:
        peak = r["peak_flops_per_s"].get("bf16" if r["path"] == "bf16" else "fp32")
        pct = 100 * r["flops"]["ours"] / r["median_s"]["ours"] / peak if peak else float("nan")
        lines.append(
            f"| {r['model']} | {r['size']}² | {r['params']['ours'] / 1e6:.1f} / {r['params']['ref'] / 1e6:.1f} | "
            f"{r['flops']['ours'] / 1e9:.1f} / {r['flops']['ref'] / 1e9:.1f} | {r['path']} | "
            f"{1e3 * r['median_s']['ours']:.0f} | {1e3 * r['median_s']['ref']:.0f} | {r['ratio_per_flop']:.2f} | "
            f"{yes_no(r['ratio_per_flop'] >= RATIO_GOAL)} | {pct:.0f} |")
    lines += ["", "References: " + "; ".join(dict.fromkeys(f"{r['model']}: {r['reference']}" for r in rows)) + ".",
              "", ("CenterNet and HandDetNet run the same inference graph (HandDetNet's corner head is training-only), "
                   "so the difference between their rows is the run-to-run spread of these timings on this machine."), ""]
    lines += ["Our fastest path against our eager fp32 (goal ≥ 3×):", "",
              "| network | eager fp32 ms | fastest path | ms | speed-up | ≥ 3× |", "| --- | ---: | --- | ---: | ---: | --- |"]
    for model in dict.fromkeys(r["model"] for r in rows):
        mine = {r["path"]: r["median_s"]["ours"] for r in rows if r["model"] == model}
        best = min(mine, key=mine.get)
        speedup = mine["eager fp32"] / mine[best]
        lines.append(f"| {model} | {1e3 * mine['eager fp32']:.0f} | {best} | {1e3 * mine[best]:.0f} | "
                     f"{speedup:.1f}× | {yes_no(speedup >= SPEEDUP_GOAL)} |")
    if not models.get("native_bf16"):
        lines += ["", ("This CPU has no native bf16 (no AMX / AVX512-BF16), so the bf16 path is not timed: emulated "
                       "bf16 is slower than fp32 here, and `precision=auto` picks fp32. The fastest path left is an "
                       "fp32 one, whose gain over eager comes from the layout and the graph optimiser alone.")]
    misses = [r for r in rows if r["ratio_per_flop"] < RATIO_GOAL and "top_ops_ms" in r]
    if misses:
        lines += ["", ("Where the time goes on the paths below the goal (profiled top operators, ms per call, "
                  "ours | reference):"), ""]
        for r in misses:
            lines.append(f"- {r['model']}, {r['path']} (×{r['ratio_per_flop']:.2f}): ours "
                         f"{top_ops_line(r['top_ops_ms']['ours'])} | reference {top_ops_line(r['top_ops_ms']['ref'])}.")
    return lines


def train_section(models: dict) -> list[str]:
    rows = models.get("train") or []
    if not rows:
        return []
    lines = ["", "## Training step", "",
             ("3DHandPoseNet at 256², its task's losses (heatmaps, 3D joints, bone losses) + backward + `Adam(fused=True)`, "
              "against the reference hourglass on a heatmap MSE with the same optimiser; FLOPs = forward + backward."),
             "", "| network | batch | path | ours s | reference s | GFLOPs (ours / ref) | speed per FLOP | ≥ 0.95 |",
             "| --- | ---: | --- | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['batch']} | {r['path']} | {r['median_s']['ours']:.2f} | "
                     f"{r['median_s']['ref']:.2f} | {r['flops']['ours'] / 1e9:.0f} / {r['flops']['ref'] / 1e9:.0f} | "
                     f"{r['ratio_per_flop']:.2f} | {yes_no(r['ratio_per_flop'] >= RATIO_GOAL)} |")
    paths = {r["path"]: r["median_s"]["ours"] for r in rows}
    if "train fp32" in paths and "train fp32 channels_last" in paths:
        lines += ["", (f"`task.channels_last=true` (the *channels_last* row) against the default NCHW step: our step "
                       f"{paths['train fp32'] / paths['train fp32 channels_last']:.2f}× faster.")]
    misses = [r for r in rows if r["ratio_per_flop"] < RATIO_GOAL and "top_ops_ms" in r]
    if misses:
        lines += ["", "Where the time goes on the steps below the goal (profiled top operators, ms per step, ours | reference):", ""]
        lines += [f"- {r['path']} (×{r['ratio_per_flop']:.2f}): ours {top_ops_line(r['top_ops_ms']['ours'])} | "
                  f"reference {top_ops_line(r['top_ops_ms']['ref'])}." for r in misses]
    return lines


def run_label(row: dict) -> str:
    """The scored run: its folder (the checkpoint's run directory) and body input size if reduced."""
    name = Path(row["checkpoint"]).parents[1].name
    return name + (f", body {row['body_input_size']}²" if row.get("body_input_size") else "")


def accuracy_section(models: dict) -> list[str]:
    rows = models.get("accuracy") or []
    lines = ["", "## Accuracy cost of each path on trained weights", ""]
    if not rows:
        return lines + ["Not measured in this run (no trained checkpoint given to bench_models.py)."]
    lines += [("`handkit-eval ckpt_path=… inference.precision=… inference.channels_last=…` on each checkpoint's "
               "test split (CPU-preset runs, which `make bench` trains when missing). "
               "Fractions in points (×100); the change is against eager fp32. ONNX Runtime is not an eval path: "
               "its parity tests hold it to torch fp32 within 1e-5 (detectors) and 1e-6 (3DHandPoseNet)."),
              "", "| task | run | metric | eager fp32 | channels_last | bf16 | bf16 change | ≤ 0.5 point |",
              "| --- | --- | --- | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        for metric in r["scores"]["eager fp32"]:
            vals = {p: s[metric] for p, s in r["scores"].items()}
            mm = metric.endswith("_mm")
            scale = 1.0 if mm else 100.0
            cells = [f"{scale * vals[p]:.2f}" if p in vals else "–" for p in ("eager fp32", "channels_last", "bf16")]
            change = scale * (vals["bf16"] - vals["eager fp32"]) if "bf16" in vals else None
            ok = "–" if change is None or mm else yes_no(abs(change) <= ACCURACY_GOAL_POINTS)
            unit = " mm" if mm else ""
            lines.append(f"| {r['task']} | {run_label(r)} | {metric} | {' | '.join(cells)} | "
                         f"{'–' if change is None else f'{change:+.2f}{unit}'} | {ok} |")
    half = next((r for r in rows if r.get("body_input_size")), None)
    full = next((r for r in rows if r["task"] == "detection" and not r.get("body_input_size")), None)
    if half and full:
        diffs = ", ".join(f"{m} {100 * (half['scores']['eager fp32'][m] - full['scores']['eager fp32'][m]):+.2f}"
                          for m in half["scores"]["eager fp32"])
        lines += ["", (f"DuHandLocNet's body net on a half-size image ({run_label(half)}), trained the same way, "
                       f"against the full-size body ({run_label(full)}), eager fp32, points: {diffs}. "
                       "One training run each: the spread between seeds is not measured here.")]
    return lines


def capture_floor_line(capture: dict, models: dict) -> str | None:
    """The compute floor of the paper-size chain on this machine: the networks' FLOPs at the best
    measured matmul rate (the practical peak), against the goal."""
    flops = {r["model"]: r["flops"]["ours"] for r in models["inference"]}
    peaks = [r["peak_flops_per_s"].get("bf16" if models.get("native_bf16") else "fp32") for r in models["inference"]]
    peaks = [p for p in peaks if p]
    if "3DHandPoseNet" not in flops or not peaks:
        return None
    peak = max(peaks)
    parts = []
    for det in ("CenterNet", "DuHandLocNet"):
        if det in flops:
            total = flops[det] + 2 * flops["3DHandPoseNet"]
            parts.append(f"{det} + two crops {total / 1e9:.0f} GFLOP -> at least {1e3 * total / peak:.0f} ms")
    if not parts:
        return None
    kind = "bf16" if models.get("native_bf16") else "fp32"
    return (f"Compute floor at paper size on this machine (the networks' FLOPs at the best {kind} 2048² matmul rate "
            f"measured, {peak / 1e9:.0f} GFLOP/s, i.e. every convolution at the matmul peak): " + "; ".join(parts)
            + f", against the {1e3 * capture['goal_s']:.0f} ms goal.")


def capture_section(capture: dict | None, models: dict | None = None) -> list[str]:
    lines = ["", "## Capture -> command", ""]
    if capture is None:
        return lines + ["Not measured (run benchmarks/bench_capture.py)."]
    lines += [(f"`{capture['command']}` (random weights: timing only; reports/capture_latency.md has every stage): "
               "detector on the 512² frame, two 256² hand crops posed as one batch, tracking, filtering, then "
               f"the mapping and one IK solve per arm; goal ≤ {capture['goal_s']} s per frame with either detector."),
              "", "| size | detector | fastest path | detect ms | pose ms | mapping + IK ms | capture -> command ms | p90 ms | goal met |",
              "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    best: dict[tuple[str, str], dict] = {}
    for c in capture["chains"]:
        key = (c["size"], c["detector"])
        if key not in best or c["median_s"]["whole"] < best[key]["median_s"]["whole"]:
            best[key] = c
    for (size, det), c in best.items():
        m = c["median_s"]
        goal = yes_no(m["whole"] <= capture["goal_s"]) if size == "paper" else "–"
        lines.append(f"| {size} | {det} | {c['path']} | {1e3 * m['detect']:.0f} | {1e3 * m['pose']:.0f} | "
                     f"{1e3 * m['command']:.2f} | {1e3 * m['whole']:.0f} | {1e3 * c['p90_s']:.0f} | {goal} |")
    floor = capture_floor_line(capture, models) if models else None
    if floor:
        lines += ["", floor]
    return lines


def teleop_section(teleop: dict | None) -> list[str]:
    lines = ["", "## Teleop loop", ""]
    if teleop is None:
        return lines + ["Not measured (run benchmarks/bench_teleop.py)."]
    lines += [(f"`{teleop['command'].strip()}` on one core: mapping + IK per control frame (goal ≤ "
              f"{teleop['goal_frame_ms']} ms for Baxter's two arms) and the servo loop's simulated seconds per wall "
              f"second (goal ≥ {teleop['goal_realtime']:.0f}×); reports/teleop_speed.md."), "",
              "| robot | arms | median ms | p90 ms | goal met |", "| --- | ---: | ---: | ---: | --- |"]
    for name, f in teleop["frames"].items():
        goal = yes_no(f["median_ms"] <= teleop["goal_frame_ms"]) if f["arms"] == 2 else "–"
        lines.append(f"| {name} | {f['arms']} | {f['median_ms']:.2f} | {f['p90_ms']:.2f} | {goal} |")
    frames = [f for f in teleop["frames"].values() if "mapping_median_ms" in f]
    if frames:
        lines += ["", "Of each frame's median, the mapping (`TeleopMapper.step`) takes " + ", ".join(
            f"{f['mapping_median_ms']:.2f} ms ({f['arms']} arm{'s' if f['arms'] > 1 else ''})" for f in frames)
            + "; the rest is the DLS IK step per arm."]
    lines += ["", "| scenario | × real time | goal met | time in `mj_step` | physics alone, × real time |",
              "| --- | ---: | --- | ---: | ---: |"]
    for name, sim in teleop["sim"].items():
        share = sim.get("physics_share")
        extra = (f"{100 * share:.0f} % | {sim['realtime'] / share:.1f}" if share else "– | –")
        lines.append(f"| {name} | {sim['realtime']:.1f} | {yes_no(sim['realtime'] >= teleop['goal_realtime'])} | {extra} |")
    if any(s.get("physics_share") for s in teleop["sim"].values()):
        lines += ["", ("*Physics alone* is the real-time factor if mapping, IK and logging took no time: where it is "
                       "itself near or below the goal, the physics settings that set the scores (2 ms steps, elliptic "
                       "cones, impratio 10, noslip iterations, condim 4 contacts; ROBOT.md §5) bound the loop on this "
                       "machine, not handkit's Python.")]
    return lines


def synth_section(synth: dict | None) -> list[str]:
    lines = ["", "## Synthetic data", ""]
    if synth is None:
        return lines + ["Not measured (run benchmarks/bench_synth.py)."]
    lines += [(f"`{synth['command'].strip()}`: frames/s on one core at {synth['size']}², generate + write (PNG + "
              f"Parquet) and render only; goal ≥ {synth['goal_fps']:.0f} with writing; reports/synth_speed.md."), "",
              "| kind | with writing, wall | with writing, CPU | render only, CPU | goal met (CPU) |",
              "| --- | ---: | ---: | ---: | --- |"]
    for kind, r in synth["kinds"].items():
        lines.append(f"| {kind} | {r['write_wall']:.0f} | {r['write_cpu']:.0f} | {r['render_cpu']:.0f} | "
                     f"{yes_no(r['write_cpu'] >= synth['goal_fps'])} |")
    lines += ["", "Per frame (CPU ms): " + "; ".join(
        f"{kind} render {1e3 / r['render_cpu']:.1f}, writing (RGB, depth and mask PNGs + Parquet) "
        f"{1e3 / r['write_cpu'] - 1e3 / r['render_cpu']:.1f}" for kind, r in synth["kinds"].items()) + "."]
    return lines


def _cpu(machine: str) -> str:
    """A machine line without its load average (the part that names the machine)."""
    return machine.split("; load average")[0]


def main() -> int:
    models = load("models")
    if models is None:
        print(f"perf_report: {RESULTS / 'models.json'} not found: run benchmarks/bench_models.py first", file=sys.stderr)
        return 2
    lines = ["# Performance", "",
             ("Generated by `python benchmarks/perf_report.py` (`make bench`) from `benchmarks/results/*.json`. "
              "Goals: issue 15. Each section names the command that measured it.")]
    capture, teleop, synth = load("capture"), load("teleop"), load("synth")
    lines += [""] + models_section(models) + train_section(models) + accuracy_section(models)
    lines += capture_section(capture, models) + teleop_section(teleop) + synth_section(synth)
    lines += ["", (f"{models['machine']} torch {models['versions']['torch']}, onnxruntime "
              f"{models['versions']['onnxruntime']}, timm {models['versions']['timm']}.")]
    others = {name: r["machine"] for name, r in (("capture", capture), ("teleop", teleop), ("synth", synth))
              if r and _cpu(r["machine"]) != _cpu(models["machine"])}
    lines += [f"The {name} section was measured on another machine: {m}" for name, m in others.items()] + [""]
    OUT.parent.mkdir(exist_ok=True)
    tmp = OUT.with_suffix(".md.tmp")
    tmp.write_text("\n".join([*lines, "", stamp_line(), ""]), encoding="utf-8")
    tmp.replace(OUT)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
