"""Every network at paper size against a plain PyTorch reference model of its family, per path.

Run: ``python benchmarks/bench_models.py [--repeats 5] [--train-repeats 3] [--only NAME ...]``.
Writes ``benchmarks/results/models.json``, which ``benchmarks/perf_report.py`` turns into
``reports/perf.md``.

For each handkit network at the paper's input size and a reference model defined below (plain
PyTorch / timm, nothing imported from handkit), batch 1 under ``inference_mode`` on the machine's
threads, the paths are:

* *eager fp32* - the module as built (NCHW);
* *channels_last* - fp32, weights and input NHWC;
* *bf16* - weights cast once to bf16, NHWC (:class:`handkit.inference.InferencePath`; where the
  CPU has native bf16 only);
* *ONNX Runtime* - the TorchScript-based export (as ``handkit-export``), CPU EP, all graph
  optimisations.

Each (model, path) pair is timed against the reference on the same path in interleaved rounds
(one call each per round, so both see the same background load), with a 2048² fp32 and bf16
matmul in every round as the practical peak. *Speed per FLOP* ratio = (our FLOPs / our median) /
(reference FLOPs / reference median); the goal is >= 0.95. FLOPs are ``FlopCounterMode``'s
(2 per multiply-add) of the fp32 forward.

The training step (3DHandPoseNet at batch 8, forward + loss + backward + fused Adam: fp32, fp32
channels-last as ``task.channels_last=true`` trains, and bf16 autocast where the CPU has native bf16) is compared the same way with the reference hourglass
trained on a heatmap MSE.

Threads sleep at barriers (``OMP_WAIT_POLICY=PASSIVE``, no ONNX Runtime spinning): see
``bench_detection_speed.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # read by OpenMP when torch loads

import argparse
import copy
import json
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import onnxruntime as ort
import timm
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.*

from benchmarks.machine import machine_line
from benchmarks.timing import count_flops, matmul_runners, ort_session_options, time_interleaved
from handkit.checkpoints import model_from_config
from handkit.config import cpu_has_native_bf16
from handkit.inference import InferencePath

RESULTS = Path(__file__).resolve().parent / "results"
MATMUL_N = 2048


# --------------------------------------------------------------------------- reference models
class RefCenterNet(nn.Module):
    """Reference CenterNet-DLA34: timm ``dla34`` levels 2-5, an FPN-style neck (1x1 laterals to
    64 channels, bilinear top-down upsampling, one 3x3 conv-BN-ReLU), and CenterNet's three
    3x3(256)-ReLU-1x1 heads: (B, 3, H, W) -> center (B, 1, H/4, W/4), size, offset (B, 2, ., .)."""

    def __init__(self, width: int = 64, head: int = 256):
        super().__init__()
        self.backbone = timm.create_model("dla34", features_only=True, out_indices=(2, 3, 4, 5))
        self.laterals = nn.ModuleList(nn.Conv2d(c, width, 1) for c in self.backbone.feature_info.channels())
        self.fuse = nn.Sequential(nn.Conv2d(width, width, 3, padding=1, bias=False), nn.BatchNorm2d(width),
                                  nn.ReLU(inplace=True))
        self.heads = nn.ModuleList(
            nn.Sequential(nn.Conv2d(width, head, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(head, out, 1))
            for out in (1, 2, 2)
        )

    def features(self, x: torch.Tensor) -> torch.Tensor:
        levels = self.backbone(x)
        y = self.laterals[-1](levels[-1])
        for level, lateral in zip(levels[-2::-1], list(self.laterals)[-2::-1]):
            y = lateral(level) + F.interpolate(y, size=level.shape[-2:], mode="bilinear", align_corners=False)
        return self.fuse(y)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        f = self.features(x)
        return tuple(h(f) for h in self.heads)


class RefDualNet(nn.Module):
    """Reference detector + body net: :class:`RefCenterNet` beside a SimpleBaseline body net (timm
    ``resnet50`` C5, 3 x ConvTranspose(256, 4x4, stride 2)-BN-ReLU, 1x1 to 10 keypoints)."""

    def __init__(self):
        super().__init__()
        self.detector = RefCenterNet()
        self.body = timm.create_model("resnet50", features_only=True, out_indices=(4,))
        layers, c = [], self.body.feature_info.channels()[-1]
        for _ in range(3):
            layers += [nn.ConvTranspose2d(c, 256, 4, stride=2, padding=1, bias=False), nn.BatchNorm2d(256),
                       nn.ReLU(inplace=True)]
            c = 256
        self.body_head = nn.Sequential(*layers, nn.Conv2d(256, 10, 1))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return (*self.detector(x), self.body_head(self.body(x)[-1]))


class RefResidual(nn.Module):
    """Newell et al.'s pre-activation bottleneck (in -> out channels, same size)."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        mid = cout // 2
        self.body = nn.Sequential(
            nn.BatchNorm2d(cin), nn.ReLU(inplace=True), nn.Conv2d(cin, mid, 1),
            nn.BatchNorm2d(mid), nn.ReLU(inplace=True), nn.Conv2d(mid, mid, 3, padding=1),
            nn.BatchNorm2d(mid), nn.ReLU(inplace=True), nn.Conv2d(mid, cout, 1),
        )
        self.skip = nn.Identity() if cin == cout else nn.Conv2d(cin, cout, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x) + self.skip(x)


class RefHourglassModule(nn.Module):
    def __init__(self, depth: int, c: int):
        super().__init__()
        self.up, self.low1, self.low3 = RefResidual(c, c), RefResidual(c, c), RefResidual(c, c)
        self.low2 = RefHourglassModule(depth - 1, c) if depth > 1 else RefResidual(c, c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        low = self.low3(self.low2(self.low1(F.max_pool2d(x, 2))))
        return self.up(x) + F.interpolate(low, scale_factor=2, mode="nearest")


class RefStackedHourglass(nn.Module):
    """Reference 2-stack hourglass (256 channels, depth 4): (B, 3, 256, 256) -> 21 heatmaps per stack."""

    def __init__(self, stacks: int = 2, c: int = 256, joints: int = 21):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, c // 4, 7, stride=2, padding=3), nn.BatchNorm2d(c // 4), nn.ReLU(inplace=True),
            RefResidual(c // 4, c // 2), nn.MaxPool2d(2), RefResidual(c // 2, c // 2), RefResidual(c // 2, c),
        )
        self.stacks = nn.ModuleList(
            nn.Sequential(RefHourglassModule(4, c), RefResidual(c, c), nn.Conv2d(c, c, 1), nn.BatchNorm2d(c),
                          nn.ReLU(inplace=True))
            for _ in range(stacks)
        )
        self.heads = nn.ModuleList(nn.Conv2d(c, joints, 1) for _ in range(stacks))
        self.merge_f = nn.ModuleList(nn.Conv2d(c, c, 1) for _ in range(stacks - 1))
        self.merge_h = nn.ModuleList(nn.Conv2d(joints, c, 1) for _ in range(stacks - 1))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        x = self.stem(x)
        out = []
        for i, (stack, head) in enumerate(zip(self.stacks, self.heads)):
            f = stack(x)
            out.append(head(f))
            if i < len(self.merge_f):
                x = x + self.merge_f[i](f) + self.merge_h[i](out[-1])
        return tuple(out)


class RefTwoStreamEfficientNet(nn.Module):
    """Reference two-stream classifier: timm ``efficientnet_b5`` on RGB and on depth (1 channel),
    logits summed: {"rgb": (B, 3, S, S), "depth": (B, 1, S, S)} -> (B, classes)."""

    def __init__(self, classes: int = 33):
        super().__init__()
        self.rgb = timm.create_model("efficientnet_b5", num_classes=classes)
        self.depth = timm.create_model("efficientnet_b5", num_classes=classes, in_chans=1)

    def forward(self, x: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.rgb(x["rgb"]) + self.depth(x["depth"])


# --------------------------------------------------------------------------- the pairs
def pairs(only: list[str] | None) -> list[dict]:
    """(name, ours, reference, example input) of every network at the paper's size."""
    specs = [
        ("CenterNet", ["experiment=det_centernet"], RefCenterNet, "CenterNet-DLA34, FPN-style neck", 512),
        ("HandDetNet", ["experiment=det_handdetnet"], RefCenterNet, "CenterNet-DLA34, FPN-style neck", 512),
        ("DuHandLocNet", ["experiment=det_duhandlocnet"], RefDualNet,
         "CenterNet-DLA34 + SimpleBaseline ResNet-50", 512),
        ("3DHandPoseNet", ["experiment=pose3d_full"], RefStackedHourglass, "2-stack hourglass, 256 ch", 256),
        ("HandClasNet", ["experiment=cls_handclasnet", "data.classes=paper_b33"], RefTwoStreamEfficientNet,
         "two timm EfficientNet-B5, summed logits", 112),
    ]
    out = []
    for name, overrides, ref_cls, ref_label, size in specs:
        if only and name not in only:
            continue
        torch.manual_seed(0)
        ours = model_from_config(overrides + ["preset=paper"]).eval()
        ref = ref_cls().eval()
        if name == "HandClasNet":
            example = {"rgb": torch.randn(1, 3, size, size), "depth": torch.randn(1, 1, size, size)}
        else:
            example = torch.randn(1, 3, size, size)
        out.append({"name": name, "ours": ours, "ref": ref, "ref_label": ref_label, "size": size, "x": example})
    return out


def flat_outputs(out) -> tuple[torch.Tensor, ...]:
    """A model's outputs as a flat tuple of tensors (for ONNX export)."""
    if isinstance(out, torch.Tensor):
        return (out,)
    if isinstance(out, dict):
        out = list(out.values())
    return tuple(t for o in out for t in flat_outputs(o))


class Flat(nn.Module):
    def __init__(self, net: nn.Module, keys: tuple[str, ...] | None):
        super().__init__()
        self.net, self.keys = net, keys

    def forward(self, *x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return flat_outputs(self.net(dict(zip(self.keys, x)) if self.keys else x[0]))


def onnx_runner(net: nn.Module, x, folder: Path, threads: int) -> Callable[[], object]:
    keys = tuple(x) if isinstance(x, dict) else None
    args = tuple(x.values()) if keys else (x,)
    names = list(keys) if keys else ["images"]
    path = folder / f"{id(net)}.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(Flat(net, keys).eval(), args, str(path), input_names=names, opset_version=17,
                          dynamo=False)
    session = ort.InferenceSession(str(path), ort_session_options(threads), providers=["CPUExecutionProvider"])
    feed = dict(zip(names, (a.numpy() for a in args)))
    return lambda: session.run(None, feed)


def path_runner(net: nn.Module, x, path: str, folder: Path, threads: int) -> Callable[[], object]:
    """One call of ``net`` on ``x`` through ``path`` (``net`` is modified for the torch paths:
    pass a copy)."""
    if path == "ONNX Runtime":
        return onnx_runner(net, x, folder, threads)
    inference = {"eager fp32": InferencePath("fp32", False), "channels_last": InferencePath("fp32", True),
                 "bf16": InferencePath("bf16", True)}[path]
    inference.prepare(net)
    xin = inference.inputs(x)
    return lambda: inference.outputs(net(xin))


def top_ops(fn: Callable[[], object], n: int = 6, calls: int = 2, inference: bool = True) -> dict[str, float]:
    """The ``n`` aten ops with the most self CPU time over ``calls`` calls of ``fn``, ms per call
    (under ``inference_mode`` unless ``inference`` is False: a training step)."""
    with torch.inference_mode(inference), torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        for _ in range(calls):
            fn()
    ops = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)[:n]
    return {e.key: e.self_cpu_time_total / 1e3 / calls for e in ops}


def inference_rows(pair: dict, paths: list[str], warmup: int, repeats: int, threads: int, folder: Path) -> list[dict]:
    ours, ref, x = pair["ours"], pair["ref"], pair["x"]
    flops = {"ours": count_flops(ours, x), "ref": count_flops(ref, x)}
    params = {"ours": sum(p.numel() for n, p in ours.named_parameters() if not n.startswith("corner_head")),
              "ref": sum(p.numel() for p in ref.parameters())}
    rows = []
    matmuls = matmul_runners(MATMUL_N)
    for path in paths:
        calls = [path_runner(copy.deepcopy(ours), x, path, folder, threads),
                 path_runner(copy.deepcopy(ref), x, path, folder, threads)]
        timed = time_interleaved(calls + [fn for _, fn, _ in matmuls], warmup, repeats)
        peak = {key: mm_flops / float(np.median(t)) for (key, _, mm_flops), t in zip(matmuls, timed[2:])}
        row = {"model": pair["name"], "size": pair["size"], "reference": pair["ref_label"], "path": path,
               "flops": flops, "params": params,
               "median_s": {"ours": float(np.median(timed[0])), "ref": float(np.median(timed[1]))},
               "times_s": {"ours": timed[0].tolist(), "ref": timed[1].tolist()},
               "peak_flops_per_s": peak}
        row["ratio_per_flop"] = (flops["ours"] / row["median_s"]["ours"]) / (flops["ref"] / row["median_s"]["ref"])
        if path != "ONNX Runtime":  # where the time goes, for the report's reasons
            row["top_ops_ms"] = {"ours": top_ops(calls[0]), "ref": top_ops(calls[1])}
        rows.append(row)
        print(f"{pair['name']} {path}: ours {1e3 * row['median_s']['ours']:.0f} ms, reference "
              f"{1e3 * row['median_s']['ref']:.0f} ms, speed per FLOP x{row['ratio_per_flop']:.2f}", flush=True)
    return rows


# --------------------------------------------------------------------------- training step
def pose_train_step_rows(batch: int, warmup: int, repeats: int) -> list[dict]:
    """3DHandPoseNet's training step (its task's losses) vs the reference hourglass on a heatmap MSE."""
    from handkit.codecs.heatmap import encode_heatmaps
    from handkit.losses import pose3d_total_loss

    torch.manual_seed(0)
    ours = model_from_config(["experiment=pose3d_full", "preset=paper"]).train()
    ref = RefStackedHourglass().train()
    size = 256
    images = torch.randn(batch, 3, size, size)
    kp2d = torch.rand(batch, 21, 2) * size
    valid = torch.ones(batch, 21, dtype=torch.bool)
    kp3d = torch.randn(batch, 21, 3)
    target = encode_heatmaps(kp2d, valid, (size // 4, size // 4), 4, 2.0)

    def ours_loss(net, x):
        out = net(x)
        return pose3d_total_loss(out, target, kp3d, joint_mask=valid, use_bone_loss=True)["loss"]

    def ref_loss(net, x):
        return sum(F.mse_loss(h.float(), target) for h in net(x))

    def step_fn(net, loss_fn, bf16, memory_format):
        """One step on a copy of ``net`` stored in ``memory_format`` (as ``task.channels_last`` does)."""
        net = copy.deepcopy(net).to(memory_format=memory_format)
        x = images.contiguous(memory_format=memory_format)
        opt = torch.optim.Adam(net.parameters(), lr=1e-4, fused=True)

        def step():
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                loss = loss_fn(net, x)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return step

    def train_flops(net, loss_fn):
        with FlopCounterMode(display=False) as counter:
            loss_fn(net, images).backward()
        net.zero_grad(set_to_none=True)
        return counter.get_total_flops()

    flops = {"ours": train_flops(ours, ours_loss), "ref": train_flops(ref, ref_loss)}
    paths = [("train fp32", False, torch.contiguous_format), ("train fp32 channels_last", False, torch.channels_last)]
    if cpu_has_native_bf16():
        paths.append(("train bf16 autocast", True, torch.contiguous_format))
    rows = []
    for label, bf16, memory_format in paths:
        calls = [step_fn(ours, ours_loss, bf16, memory_format), step_fn(ref, ref_loss, bf16, memory_format)]
        times = time_interleaved(calls, warmup, repeats, inference=False)
        med = {"ours": float(np.median(times[0])), "ref": float(np.median(times[1]))}
        row = {"model": "3DHandPoseNet", "size": size, "batch": batch, "reference": "2-stack hourglass, heatmap MSE",
               "path": label, "flops": flops, "median_s": med, "times_s": {"ours": times[0].tolist(), "ref": times[1].tolist()},
               "ratio_per_flop": (flops["ours"] / med["ours"]) / (flops["ref"] / med["ref"]),
               "top_ops_ms": {"ours": top_ops(calls[0], calls=1, inference=False),
                              "ref": top_ops(calls[1], calls=1, inference=False)}}
        rows.append(row)
        print(f"3DHandPoseNet {label} batch {batch}: ours {med['ours']:.2f} s, reference {med['ref']:.2f} s, "
              f"speed per FLOP x{row['ratio_per_flop']:.2f}", flush=True)
    return rows


# --------------------------------------------------------------------------- accuracy cost
#: the eval paths whose scores are compared with fp32 (handkit-eval ``inference.*``)
ACCURACY_PATHS = {"eager fp32": ("fp32", "false"), "channels_last": ("fp32", "true"), "bf16": ("bf16", "true")}
#: metrics compared per task, in points (x100) for fractions
ACCURACY_METRICS = {"pose3d": ("auc_20_50", "mean_epe_mm"), "detection": ("hand_ap", "hand_ap50", "left_ap50", "right_ap50")}


def accuracy_rows(checkpoints: list[tuple[str, Path, tuple[str, ...]]], folder: Path) -> list[dict]:
    """Test metrics of trained checkpoints ((task, last.ckpt, paths) with paths keys of
    :data:`ACCURACY_PATHS`) through ``handkit-eval`` (bf16 only where the CPU has native bf16)."""
    import subprocess

    import yaml

    rows = []
    for task, ckpt, paths in checkpoints:
        if not ckpt.is_file():
            print(f"accuracy: {ckpt} not found, {task} skipped (make bench trains it)")
            continue
        scores = {}
        for path in paths:
            precision, channels_last = ACCURACY_PATHS[path]
            if precision == "bf16" and not cpu_has_native_bf16():
                continue
            out = folder / f"{task}_{len(rows)}_{precision}_{channels_last}"
            subprocess.run([sys.executable, "-m", "handkit.cli.eval", f"ckpt_path={ckpt}",
                            f"inference.precision={precision}", f"inference.channels_last={channels_last}",
                            f"hydra.run.dir={out}"], check=True, capture_output=True)
            test = json.loads((out / "metrics.json").read_text())["metrics"]["test"]
            scores[path] = {k: float(test[k]) for k in ACCURACY_METRICS[task]}
        run_cfg = yaml.safe_load((ckpt.parent.parent / "config.yaml").read_text())
        label = f"{ckpt.parents[1].name} ({run_cfg.get('experiment_name') or '?'})"
        body = run_cfg["model"].get("body_input_size")
        if body:
            label += f", body {body}² of {run_cfg['model']['input_size']}²"
        rows.append({"task": task, "checkpoint": str(ckpt), "experiment": label, "scores": scores,
                     "body_input_size": body})
        print(f"accuracy {task}: " + "; ".join(f"{p} {v}" for p, v in scores.items()), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed rounds per path")
    ap.add_argument("--warmup", type=int, default=2, help="untimed calls per path")
    ap.add_argument("--train-repeats", type=int, default=3, help="timed training steps (0: skip)")
    ap.add_argument("--train-batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--only", nargs="*", help="model names to time (default all)")
    ap.add_argument("--pose-ckpt", type=Path, default=Path("runs/bench/pose3d_full/checkpoints/last.ckpt"),
                    help="a trained 3DHandPoseNet checkpoint for the accuracy cost of each path (make bench trains one)")
    ap.add_argument("--det-ckpt", type=Path,
                    default=Path("runs/bench/det_duhandlocnet_sides/checkpoints/last.ckpt"),
                    help="a trained detector checkpoint for the accuracy cost (make bench trains one)")
    ap.add_argument("--det-half-body-ckpt", type=Path,
                    default=Path("runs/bench/det_duhandlocnet_sides_body64/checkpoints/last.ckpt"),
                    help="the same detector trained with model.body_input_size at half its input (the AP effect)")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    torch.set_num_threads(args.threads)
    paths = ["eager fp32", "channels_last"] + (["bf16"] if cpu_has_native_bf16() else []) + ["ONNX Runtime"]
    start, load_start = time.perf_counter(), os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for pair in pairs(args.only):
            rows += inference_rows(pair, paths, args.warmup, args.repeats, args.threads, Path(tmp))
    train = pose_train_step_rows(args.train_batch, 1, args.train_repeats) if args.train_repeats else []
    with tempfile.TemporaryDirectory() as tmp:
        every = tuple(ACCURACY_PATHS)
        accuracy = accuracy_rows([("pose3d", args.pose_ckpt, every), ("detection", args.det_ckpt, every),
                                  ("detection", args.det_half_body_ckpt, ("eager fp32",))], Path(tmp))
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / "models.json"
    record = {"command": "python benchmarks/bench_models.py " + " ".join(sys.argv[1:]), "threads": args.threads,
              "omp_wait_policy": os.environ["OMP_WAIT_POLICY"], "native_bf16": cpu_has_native_bf16(),
              "repeats": args.repeats, "warmup": args.warmup, "inference": rows, "train": train,
              "accuracy": accuracy,
              "load_start": load_start, "load_end": os.getloadavg(),
              "total_s": time.perf_counter() - start, "machine": machine_line(),
              "versions": {"torch": torch.__version__, "onnxruntime": ort.__version__, "timm": timm.__version__}}
    tmp_out = out.with_suffix(".json.tmp")
    tmp_out.write_text(json.dumps(record, indent=1))
    tmp_out.replace(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
