"""Capture-chain latency at batch 1 on the CPU: per stage and for the whole chain, per execution path.

Run: ``python benchmarks/bench_capture.py [--repeats 15] [--threads 2] [--out reports/capture_latency.md]``
(``--quick``: a smoke run, CPU preset and 256 px MediaPipe only, 2 repeats). Writes the report
through :func:`handkit.outputs.atomic_output_file` (tool ``bench_capture``), which lists it in the
reports folder's ledger.

The handkit chain is built as a user builds it: the benchmark writes a temporary training-run folder
per network (``config.yaml`` with the composed ``model`` / ``data`` config, ``checkpoints/last.ckpt``
= ``{"state_dict": {"model.<k>": v}}`` of a randomly initialised network from
:func:`handkit.checkpoints.model_from_config`) and loads it with the ``handkit`` capture backend
(:class:`~handkit.capture.backends.handkit_nets.HandkitNets`, i.e. ``load_detector`` /
``load_estimator``), and its ONNX detector with ``handkit.export.export_onnx`` + ``load_detector``.
Networks: DuHandLocNet (``experiment=det_duhandlocnet``) and CenterNet (``experiment=det_centernet``)
detectors and 3DHandPoseNet (``experiment=pose3d_full``), at the paper sizes (detector 512², pose
256², full width) and at ``preset=cpu`` (128², 64²). Weights are random: the numbers are timings
only.

One frame = a 512² RGB-D frame of two hands rendered by :func:`handkit.teleop.closed_loop.render_sequence`
from a :func:`handkit.teleop.pilots.move_pilot` circle stream (a few frames, played back and forth).
Stages per frame, all inside one :meth:`handkit.capture.pipeline.CapturePipeline.process` call:

- detect: ``Detector.detect`` (letterbox, network, max-pool peak decoding top-10, box mapping);
- crop: ``PoseEstimator.crops`` of the two hands (``crop_hand``, mirroring of the left hand);
- pose: ``PoseEstimator.predict`` (both crops as one batch) + ``lift``;
- wrist + track + filter: the rest of ``process`` (``HandTracker``, depth wrist, One Euro
  ``HandFilter``, record building), with ``conf/capture/settings.yaml``'s tracker / filter / wrist.

The random detector's boxes are meaningless (and its sides mostly ``unknown``, which the tracker
would never confirm), so the two hands posed are the renderer's mask boxes and sides, after the
detector has run on the frame: every stage does its full work.

Paths: eager fp32; fp32 with channels_last weights; bf16 autocast (``precision=bf16``); bf16
autocast with channels_last weights; ONNX Runtime (the detector's ``handkit-export`` graph through
``load_detector``; the pose net through ``torch.onnx.export(dynamo=True)``, because the
TorchScript-based exporter that ``handkit.export`` uses fails on 3DHandPoseNet). channels_last is
not a ``load_detector`` option: the benchmark converts the loaded networks in place.

MediaPipe Hands (``model_complexity`` 0 and 1, static-image and video mode) runs in the same
``CapturePipeline`` on 256² and 512² renders of the same two hands, when MediaPipe is installed.

Within a block (one detector at one size, or all MediaPipe settings) the paths are timed in
interleaved rounds, one frame per path per round, after warm-up, so that they share the background
load, with an untimed pause (``--gap-ms``, 100) before each frame.

Threads run as a user's ``handkit-capture`` runs them: torch's OpenMP with the environment's
``OMP_WAIT_POLICY`` (unset: libgomp's default, spinning briefly before sleeping) and ONNX Runtime
with its default spinning. Unlike ``bench_detection_speed.py`` this does not set
``OMP_WAIT_POLICY=PASSIVE``: on this 2-vCPU VM, waking sleeping OpenMP threads made the CPU-preset
3DHandPoseNet (two 64² crops) 70-100 ms instead of 13-16 ms. The pause is there because ONNX
Runtime's spinning threads outlive a run by over 20 ms and slow the next path's torch threads by
up to 3x (a frame of one path never follows another's in a real chain); after 100 ms they are gone.
"""

from __future__ import annotations

import os

#: the environment's OMP_WAIT_POLICY, as torch's OpenMP (libgomp) reads it when torch loads
WAIT_POLICY = os.environ.get("OMP_WAIT_POLICY")

import argparse
import dataclasses
import json
import shlex
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
from omegaconf import OmegaConf
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.*

from benchmarks.machine import machine_line
from handkit.capture.backends.handkit_nets import HandkitNets
from handkit.capture.backends.mediapipe_hands import INSTALL_HINT, MediaPipeHands, mediapipe_available
from handkit.capture.estimators import OnnxPoseNetwork
from handkit.capture.filters import HandFilter
from handkit.capture.pipeline import CapturePipeline
from handkit.capture.tracking import HandTracker
from handkit.capture.types import Frame, HandDetection
from handkit.checkpoints import model_from_config
from handkit.config import CONF_DIR, compose_config, cpu_has_native_bf16
from handkit.export import export_onnx, export_pose_onnx
from handkit.outputs import atomic_output_file
from handkit.reports.stamp import stamp_line
from handkit.skeleton import WRIST
from handkit.teleop.closed_loop import RenderedSequence, render_sequence
from handkit.teleop.mapping import MappingConfig
from handkit.teleop.pilots import move_pilot
from handkit.teleop.session import build_session

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"  # machine-readable results, read by benchmarks/perf_report.py
TOOL = "bench_capture"
#: size label -> extra Hydra overrides
SIZES = {"paper": [], "cpu preset": ["preset=cpu"]}
#: detector name -> (experiment, size label -> extra overrides)
DETECTORS = {
    "duhandlocnet": ("det_duhandlocnet", {}),
    "duhandlocnet body ½": ("det_duhandlocnet", {"paper": ["model.body_input_size=256"],
                                                 "cpu preset": ["model.body_input_size=64"]}),
    "centernet": ("det_centernet", {}),
}
POSE_EXPERIMENT = "pose3d_full"
HANDS = 2
FRAME_SIZE = 512  # the rendered camera frame of the handkit chain (the detector letterboxes it)
MP_SIZES = (256, 512)
FPS = 30.0
GOAL_S = 0.25  # the goal per frame, paper-size capture -> command on 2 cores (issue 15)
PAPER_DELAY_S = 0.68  # paper A/B capture-to-robot delay (SPEC §6, table B-VIII)
STAGES = ("detect", "crop", "pose", "post", "command", "whole")
STAGE_NAMES = {"detect": "detect", "crop": "crop", "pose": f"pose ({HANDS} crops)",
               "post": "wrist + track + filter", "command": "mapping + IK", "whole": "capture -> command"}
ROBOT = "baxter_inspire"  # the two-arm robot the records are mapped onto


@dataclasses.dataclass(frozen=True)
class PathSpec:
    name: str
    precision: str  # fp32 | bf16 (torch networks)
    channels_last: bool
    onnx: bool


PATHS = (
    PathSpec("eager fp32", "fp32", False, False),
    PathSpec("fp32, channels_last", "fp32", True, False),
    PathSpec("bf16, channels_last", "bf16", True, False),
    PathSpec("ONNX Runtime", "fp32", False, True),
)


# --------------------------------------------------------------------------- inputs
def render_frames(size: int, n: int) -> RenderedSequence:
    """``n`` frames (at 30 frames/s) of the two hands of a circle pilot stream, rendered at ``size``²."""
    frames = move_pilot("circle", MappingConfig(), duration_s=max(n / FPS, 0.1))[:n]
    seq = render_sequence(frames, "5", image_size=size, seed=0)
    for side, boxes in seq.boxes.items():
        if not np.isfinite(boxes).all():
            raise RuntimeError(f"render_frames: the {side} hand leaves the {size}² frame")
    return seq


class FramePlayer:
    """Frames of ``seq`` played forth and back (no jump for video-mode trackers), index and time increasing."""

    def __init__(self, seq: RenderedSequence):
        n = len(seq.rgb)
        self.seq, self.order, self.index = seq, list(range(n)) + list(range(n - 2, 0, -1)), 0

    def next(self) -> tuple[Frame, int]:
        k = self.order[self.index % len(self.order)]
        frame = Frame(self.index, self.index / FPS, self.seq.rgb[k], self.seq.depth[k], self.seq.K,
                      name=f"render#{k}")
        self.index += 1
        return frame, k


def capture_settings() -> dict:
    """Tracker, filter and wrist settings of ``conf/capture/settings.yaml``."""
    cfg = OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR) / "capture" / "settings.yaml"), resolve=True)
    return {key: cfg[key] for key in ("tracker", "filter", "wrist", "fov_deg")}


def make_pipeline(backend, settings: dict) -> CapturePipeline:
    return CapturePipeline(backend, HandTracker(**settings["tracker"]), HandFilter(**settings["filter"]), FPS,
                           fov_deg=float(settings["fov_deg"]), depth_window=int(settings["wrist"]["depth_window"]),
                           depth_gap_mm=float(settings["wrist"]["depth_gap_mm"]))


# --------------------------------------------------------------------------- run folders
def write_run(folder: Path, overrides: list[str], sections: tuple[str, ...]) -> tuple[Path, nn.Module, dict]:
    """A run folder as ``handkit-train`` leaves it, holding a randomly initialised network:
    (checkpoint path, the network, its resolved model config)."""
    cfg = compose_config("train", overrides)
    torch.manual_seed(0)
    model = model_from_config(overrides).eval()
    run = {key: OmegaConf.to_container(cfg[key], resolve=True) for key in sections}
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(run)), encoding="utf-8")
    ckpt = folder / "checkpoints" / "last.ckpt"
    torch.save({"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()}}, ckpt)
    return ckpt, model, run["model"]


def n_params(model: nn.Module, skip: str = "corner_head") -> int:
    return sum(p.numel() for name, p in model.named_parameters() if not name.startswith(skip))


def ort_options(threads: int) -> ort.SessionOptions:
    """ONNX Runtime's default session options (all graph optimisations, spinning on) with ``threads``
    intra-op threads."""
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.intra_op_num_threads = threads
    return options


def pose_onnx(net: nn.Module, size: int, folder: Path) -> tuple[Path, list[str]]:
    """The pose net through :func:`handkit.export.export_pose_onnx` (dynamic batch) and its parity
    with torch fp32 on random crops; (the ONNX file, notes)."""
    start = time.perf_counter()
    path = export_pose_onnx(net, folder / f"pose_{size}.onnx", size)
    notes = [f"handkit.export.export_pose_onnx (TorchScript exporter, opset 17): {time.perf_counter() - start:.0f} s"]
    images = torch.randn(HANDS, 3, size, size, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        ref = net.eval()(images)
    got = OnnxPoseNetwork(path, ort_options(1))(images.numpy())
    diffs = [float(np.abs(got["heatmaps"] - ref["heatmaps"][-1].numpy()).max()),
             float(np.abs(got["kp3d_norm"] - ref["kp3d_norm"].numpy()).max())]
    notes.append(f"ONNX Runtime vs torch fp32 on random crops: max |diff| heatmaps {diffs[0]:.1e}, "
                 f"normalised joints {diffs[1]:.1e}")
    return path, notes


# --------------------------------------------------------------------------- chains
class StagedHandkit:
    """Capture backend: the ``handkit`` backend's Detector on the frame, then its PoseEstimator on the
    rendered hands' boxes and sides (see the module docstring); records each stage's seconds."""

    def __init__(self, nets: HandkitNets, seq: RenderedSequence):
        self.detector, self.pose, self.seq = nets.detector, nets.pose, seq
        self.name = nets.name
        self.last: dict[str, float] = {}
        self.k = 0

    def detect(self, frame: Frame) -> list[HandDetection]:
        t0 = time.perf_counter()
        self.detector.detect(frame.rgb, frame.depth)
        t1 = time.perf_counter()
        sides = sorted(self.seq.boxes)
        boxes = np.stack([self.seq.boxes[s][self.k] for s in sides])
        crops, affines, mirrored = self.pose.crops(frame.rgb, boxes, sides)
        t2 = time.perf_counter()
        norm, uv = self.pose.predict(crops)
        kp3d_rel, kp2d = self.pose.lift(norm, uv, affines, mirrored)
        t3 = time.perf_counter()
        # random weights put the wrist pixel anywhere (background depth, no record): use the rendered one
        truth = {r.side: r.kp3d[WRIST] for r in self.seq.truth[self.k]}
        for i, side in enumerate(sides):
            p = self.seq.K @ truth[side]
            kp2d[i, WRIST] = p[:2] / p[2]
        self.last = {"detect": t1 - t0, "crop": t2 - t1, "pose": t3 - t2}
        return [HandDetection(b, s, 1.0, uv_, rel) for b, s, uv_, rel in zip(boxes, sides, kp2d, kp3d_rel)]


class TimedBackend:
    """Any capture backend, its ``detect`` timed as one stage (``detect``)."""

    def __init__(self, backend):
        self.backend, self.name, self.last = backend, backend.name, {}

    def detect(self, frame: Frame) -> list[HandDetection]:
        t0 = time.perf_counter()
        out = self.backend.detect(frame)
        self.last = {"detect": time.perf_counter() - t0}
        return out


class Chain:
    """One path: a CapturePipeline over a FramePlayer; ``step()`` times one frame."""

    def __init__(self, label: str, backend, seq: RenderedSequence, settings: dict, note: str = ""):
        self.label, self.backend, self.note = label, backend, note
        self.pipeline = make_pipeline(backend, settings)
        session = build_session(ROBOT)
        self.robot, self.ik, self.mapper = session.robot, session.ik, session.mapper()
        self.q = {a: self.robot.init_arm_q[a].copy() for a in self.robot.arms}
        self.player = FramePlayer(seq)
        self.times: dict[str, list[float]] = {s: [] for s in STAGES}
        self.hands_found: list[int] = []
        self.records: list[int] = []

    def step(self, record: bool) -> None:
        frame, k = self.player.next()
        if isinstance(self.backend, StagedHandkit):
            self.backend.k = k
        found = self.pipeline.stats["detections"]
        start = time.perf_counter()
        records, _ = self.pipeline.process(frame)
        captured = time.perf_counter()
        for arm, c in self.mapper.step(records).items():  # the commands the robot servos to
            self.q[arm] = self.ik.solve(arm, self.q[arm], c.pos, c.quat,
                                        max_delta=self.robot.max_joint_velocity[arm] / FPS).q
        end = time.perf_counter()
        if not record:
            return
        stages = dict(self.backend.last)
        stages["post"] = captured - start - sum(stages.values())
        stages["command"] = end - captured
        stages["whole"] = end - start
        for key, value in stages.items():
            self.times[key].append(value)
        self.hands_found.append(self.pipeline.stats["detections"] - found)
        self.records.append(len(records))

    def warm(self, n: int) -> None:
        for _ in range(n):
            self.step(False)

    def result(self) -> dict:
        return {key: np.array(v) for key, v in self.times.items() if v}


def time_round_robin(chains: list[Chain], warmup: int, repeats: int, gap_s: float) -> None:
    """``warmup`` untimed frames per chain, then ``repeats`` rounds of one timed frame per chain, each
    after an untimed pause of ``gap_s`` (the previous path's spinning threads settle)."""
    for chain in chains:
        chain.warm(warmup)
    for _ in range(repeats):
        for chain in chains:
            time.sleep(gap_s)
            chain.step(True)


# --------------------------------------------------------------------------- blocks
def handkit_blocks(args, settings: dict, seq: RenderedSequence, tmp: Path, rows: list, models: list,
                   notes: dict) -> None:
    native = cpu_has_native_bf16()
    sources: dict[str, int] = {}
    notes["wrist source of the handkit chains' records (warm-up included)"] = [str(sources)]  # filled below
    for size_label in args.sizes:
        extra = SIZES[size_label]
        pose_ckpt, pose_net, pose_cfg = write_run(tmp / f"pose_{len(models)}", [f"experiment={POSE_EXPERIMENT}", *extra],
                                                  ("model", "data"))
        pose_size = int(pose_cfg["input_size"])
        models.append((size_label, "3DHandPoseNet", " ".join([f"experiment={POSE_EXPERIMENT}", *extra]),
                       f"{pose_size}²", n_params(pose_net)))
        pose_onnx_path, export_notes = pose_onnx(pose_net, pose_size, tmp)
        notes[f"pose ONNX export, {size_label} ({pose_size}²)"] = export_notes
        print(f"{size_label}: pose ONNX export: {' / '.join(export_notes)}", flush=True)
        del pose_net
        for det_name, (experiment, variant) in DETECTORS.items():
            overrides = [f"experiment={experiment}", *extra, *variant.get(size_label, [])]
            det_ckpt, det_net, det_cfg = write_run(tmp / f"{det_name}_{len(models)}", overrides, ("model",))
            det_size = int(det_cfg["input_size"])
            models.append((size_label, det_name, " ".join(overrides), f"{det_size}²", n_params(det_net)))
            det_onnx = export_onnx(det_net, tmp / f"{det_name}_{det_size}.onnx", det_size, k=10)
            del det_net
            chains, specs = [], []
            for spec in PATHS:
                label = f"{size_label}: {det_name} {det_size}² + pose {pose_size}², {spec.name}"
                if spec.precision == "bf16" and not native and size_label == "paper":
                    rows.append((size_label, det_name, det_size, pose_size, spec.name, None,
                                 "skipped: no native bf16 on this CPU (emulated, slow)"))
                    continue
                note = ""
                nets = HandkitNets(str(det_onnx if spec.onnx else det_ckpt), str(pose_ckpt), max_hands=HANDS,
                                   precision=spec.precision, channels_last=spec.channels_last)
                if spec.onnx:
                    nets.pose.network = OnnxPoseNetwork(pose_onnx_path, ort_options(args.threads))
                if spec.precision == "bf16" and not native:
                    note = "bf16 emulated (no native bf16 on this CPU)"
                chains.append(Chain(label, StagedHandkit(nets, seq), seq, settings, note))
                specs.append(spec)
            print(f"timing {size_label} {det_name}: {len(chains)} paths x {args.repeats} frames", flush=True)
            time_round_robin(chains, args.warmup, args.repeats, args.gap_ms / 1e3)
            for spec, chain in zip(specs, chains):
                res = chain.result()
                if min(chain.records) != HANDS:
                    raise RuntimeError(f"{chain.label}: {min(chain.records)} records in a frame, expected {HANDS}")
                rows.append((size_label, det_name, det_size, pose_size, spec.name, res, chain.note))
                for source, count in chain.pipeline.stats["wrist_sources"].items():
                    sources[source] = sources.get(source, 0) + count
                print(f"  {spec.name}: " + ", ".join(f"{k} {1e3 * np.median(v):.1f} ms" for k, v in res.items()),
                      flush=True)
    notes["wrist source of the handkit chains' records (warm-up included)"] = [
        ", ".join(f"{source}: {count}" for source, count in sorted(sources.items()))]


def mediapipe_block(args, settings: dict, seqs: dict[int, RenderedSequence], mp_rows: list) -> None:
    chains, keys = [], []
    for size in args.mp_sizes:
        for complexity in (0, 1):
            for static in (True, False):
                backend = MediaPipeHands(model_complexity=complexity, max_num_hands=HANDS, static_image_mode=static)
                chains.append(Chain(f"mediapipe {size} c{complexity} {'static' if static else 'video'}",
                                    TimedBackend(backend), seqs[size], settings))
                keys.append((size, complexity, "static image" if static else "video"))
    print(f"timing mediapipe: {len(chains)} settings x {args.mp_repeats} frames", flush=True)
    time_round_robin(chains, args.warmup, args.mp_repeats, args.gap_ms / 1e3)
    for key, chain in zip(keys, chains):
        res = chain.result()
        mp_rows.append((*key, res, float(np.mean(chain.hands_found)), float(np.mean(chain.records))))
        print(f"  {chain.label}: whole {1e3 * np.median(res['whole']):.1f} ms, "
              f"{np.mean(chain.hands_found):.2f} hands found per frame", flush=True)
        chain.backend.backend.close()


# --------------------------------------------------------------------------- report
def ms(times: np.ndarray) -> str:
    return f"{1e3 * np.median(times):.1f} ({1e3 * np.percentile(times, 90):.1f})"


def write_report(out: Path, args, rows, mp_rows, models, notes, mp_status, load_start, total_s) -> None:
    mp_version = "not installed"
    if mediapipe_available():
        import mediapipe

        mp_version = mediapipe.__version__
    native = cpu_has_native_bf16()
    load_end = os.getloadavg()
    fmt_load = lambda load: ", ".join(f"{x:.2f}" for x in load)
    command = "python benchmarks/bench_capture.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    lines = [
        "# Capture-chain latency (CPU, batch 1, two hands per frame)" + (" — smoke run (--quick), not for citing" if args.quick else ""),
        "",
        (f"`{command.strip()}`: {args.threads} threads (torch intra-op threads and the pose ONNX Runtime "
         f"session's intra-op threads; OMP_WAIT_POLICY "
         f"{'unset (libgomp default: spin briefly, then sleep)' if WAIT_POLICY is None else '= ' + WAIT_POLICY}; "
         f"ONNX Runtime spinning on, its default), {args.repeats} timed frames per handkit path and "
         f"{args.mp_repeats} per MediaPipe setting after {args.warmup} warm-up frames each. The paths of one block "
         f"are timed in interleaved rounds (one frame per path per round, each after an untimed {args.gap_ms:.0f} ms "
         f"pause so that the previous path's spinning threads have settled). Cells: median (p90) ms over the "
         f"timed frames; frames/s = 1 / median whole chain."),
        "",
        (f"**Weights are random** (timing only: no accuracy is implied). {HANDS} hands per frame, every frame. "
         f"Frames: {FRAME_SIZE}x{FRAME_SIZE} RGB-D renders of both hands (`render_sequence` of a `move_pilot` circle "
         f"stream, {args.frames} frames played forth and back) for the handkit chain; MediaPipe on renders of the "
         f"same hands at {', '.join(f'{s}x{s}' for s in args.mp_sizes) or '(none)'}. The random detector runs on the whole "
         f"frame (its full cost), then the renderer's two boxes and sides are cropped and posed (a random "
         f"detector's boxes and `unknown` sides would never pass the tracker)."),
        "",
        (f"Stages, inside one `CapturePipeline.process` call: *detect* = `Detector.detect` (letterbox + "
         f"network + max-pool peak decoding, top 10, + box mapping); *crop* = `PoseEstimator.crops` of the "
         f"{HANDS} hands; *pose* = `PoseEstimator.predict` ({HANDS} crops as one batch) + `lift`; *wrist + track + "
         f"filter* = the rest of `process`: `HandTracker`, depth wrist, One Euro `HandFilter` (settings of "
         f"`conf/capture/settings.yaml`) and record building; then *mapping + IK* = `TeleopMapper.step` of the "
         f"frame's records and one `DLSIK.solve` per arm of {ROBOT} (the joint command). *capture -> command* is "
         f"all of it. Networks are loaded from temporary run folders "
         f"(`config.yaml` + `checkpoints/last.ckpt`) by the `handkit` backend (`load_detector` / `load_estimator`). "
         f"*duhandlocnet body ½*: DuHandLocNet with `model.body_input_size` half the detector's input."),
        "",
        (f"Paths (`backends.handkit.precision` / `channels_last`, :mod:`handkit.inference`; every torch path "
         f"folds conv-BN pairs): *eager fp32* (`precision=fp32 channels_last=false`); *fp32, channels_last*; "
         f"*bf16, channels_last* (`precision=bf16`: weights cast once, the default `auto` on this CPU); "
         f"*ONNX Runtime*: the detector's `handkit-export` graph (`export_onnx`, k = 10) through "
         f"`load_detector` (its session has ONNX Runtime's default options, so --threads does not reach it: "
         f"intra-op threads = the physical cores) and the pose net's `handkit.export.export_pose_onnx` graph, "
         f"run by a session of its own with "
         f"{args.threads} intra-op threads. In that path the two spinning sessions and the numpy stages after "
         f"them share the cores, which its pose and wrist + track + filter times include. This CPU "
         + ("**has native bf16** (AMX-BF16 / AVX512-BF16): bf16 runs on the bf16 units."
            if native else "**has no native bf16**: bf16 is emulated and slow; it is timed at the CPU "
            "preset only.")),
        "",
        "## Networks",
        "",
        "| size | network | overrides | input | params (M) |",
        "| --- | --- | --- | ---: | ---: |",
    ]
    for size_label, name, overrides, inp, params in models:
        lines.append(f"| {size_label} | {name} | `{overrides}` | {inp} | {params / 1e6:.2f} |")
    lines += [
        "",
        ("DuHandLocNet's parameters include its body net (it runs at inference: it gives the sides). The paper "
         "sizes are SPEC's (detector 512², pose 256²); HandClasNet (112² crops) is not in the chain yet "
         "(`backend.classifier` must be null), so no classifier stage is timed."),
        "",
        "## handkit chain",
        "",
        ("| size | detector | pose | path | " + " | ".join(STAGE_NAMES[s] for s in STAGES)
         + " | frames/s | note |"),
        "| --- | --- | --- | --- |" + " ---: |" * (len(STAGES) + 1) + " --- |",
    ]
    for size_label, det, det_size, pose_size, path, res, note in rows:
        if res is None:
            lines.append(f"| {size_label} | {det} {det_size}² | {pose_size}² | {path} |" + " – |" * (len(STAGES) + 1)
                         + f" {note} |")
            continue
        cells = " | ".join(ms(res[s]) for s in STAGES)
        lines.append(f"| {size_label} | {det} {det_size}² | {pose_size}² | {path} | {cells} | "
                     f"{1 / np.median(res['whole']):.2f} | {note} |")
    lines += [
        "",
        ("Fastest path per stage (by median) and block; *best mix* = the sum of the fastest detect, crop, pose, "
         "wrist + track + filter and mapping + IK medians (paths combined: not timed as one chain):"),
        "",
        "| size | detector | detect | pose | capture -> command | capture -> command ms | frames/s | best mix ms |",
        "| --- | --- | --- | --- | --- | ---: | ---: | ---: |",
    ]
    timed = [r for r in rows if r[5] is not None]
    best_whole = {}
    for size_label, det in dict.fromkeys((r[0], r[1]) for r in timed):
        block = [r for r in timed if r[:2] == (size_label, det)]
        fastest = {s: min(block, key=lambda r: np.median(r[5][s])) for s in STAGES}
        mix = sum(np.median(fastest[s][5][s]) for s in ("detect", "crop", "pose", "post", "command"))
        whole = np.median(fastest["whole"][5]["whole"])
        best_whole[size_label, det] = (whole, fastest["whole"][4], np.percentile(fastest["whole"][5]["whole"], 90))
        lines.append(f"| {size_label} | {det} | {fastest['detect'][4]} ({1e3 * np.median(fastest['detect'][5]['detect']):.1f} ms) "
                     f"| {fastest['pose'][4]} ({1e3 * np.median(fastest['pose'][5]['pose']):.1f} ms) | {fastest['whole'][4]} "
                     f"| {1e3 * whole:.1f} | {1 / whole:.2f} | {1e3 * mix:.1f} |")
    lines += ["", "## Goal and the papers' delay", ""]
    for (size_label, det), (whole, path, p90) in best_whole.items():
        if size_label != "paper":
            continue
        met = "**met**" if whole <= GOAL_S else "**not met**"
        lines.append(
            f"- paper-size chain with {det}: fastest capture -> command {whole:.3f} s per frame median, {p90:.3f} s p90 "
            f"({path}, {1 / whole:.2f} frames/s), against the goal of ≤ {GOAL_S:.2f} s per frame with "
            f"{args.threads} threads on this {os.cpu_count()}-core CPU: {met} by the median ({whole / GOAL_S:.2f}x "
            f"the goal{'; the p90 frame is over it' if whole <= GOAL_S < p90 else ''}); "
            f"{100 * whole / PAPER_DELAY_S:.0f} % of the papers' {PAPER_DELAY_S:.2f} s capture-to-robot delay "
            f"(which also holds the camera, the robot's control loop and its motion; measured with GPUs)."
        )
    if not any(s == "paper" for s, _ in best_whole):
        lines.append("- the paper-size chain was not timed in this run (--quick or --sizes): the goal is not assessed.")
    for (size_label, det), (whole, path, _) in best_whole.items():
        if size_label != "paper":
            lines.append(f"- {size_label} chain with {det}: fastest whole chain {1e3 * whole:.1f} ms ({path}, "
                         f"{1 / whole:.1f} frames/s).")
    lines += ["", "## MediaPipe backend", ""]
    if mp_rows:
        lines += [
            (f"`MediaPipeHands` (mediapipe {mp_version}, the legacy hands graph, its models on one CPU thread), "
             f"max_num_hands = {HANDS}, default confidences, inside the same `CapturePipeline`; *backend* = "
             f"`MediaPipeHands.detect` (palm detection + landmarks; in video mode palm detection runs only when "
             f"tracking is lost). Pretrained weights (shipped in the wheel)."),
            "",
            "| frame | model_complexity | mode | backend | wrist + track + filter | whole chain | frames/s | hands found per frame | records per frame |",
            "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for size, complexity, mode, res, found, recs in mp_rows:
            lines.append(f"| {size}x{size} | {complexity} | {mode} | {ms(res['detect'])} | {ms(res['post'])} | "
                         f"{ms(res['whole'])} | {1 / np.median(res['whole']):.1f} | {found:.2f} | {recs:.2f} |")
        fastest = min(mp_rows, key=lambda r: np.median(r[3]["whole"]))
        lines += ["", (f"Fastest MediaPipe setting: {fastest[0]}x{fastest[0]}, complexity {fastest[1]}, {fastest[2]} "
                       f"mode, {1e3 * np.median(fastest[3]['whole']):.1f} ms per frame "
                       f"({1 / np.median(fastest[3]['whole']):.1f} frames/s).")]
    else:
        lines.append(f"Skipped: {mp_status}")
    lines += ["", "## Notes", ""]
    for key, items in notes.items():
        lines.append(f"- {key}: " + "; ".join(items) + ".")
    lines += [
        "",
        (f"Load average (1, 5, 15 min) at the start {fmt_load(load_start)}, at the end {fmt_load(load_end)} "
         f"(other jobs may share these cores); total run {total_s:.0f} s."),
        "",
        f"{machine_line()} torch {torch.__version__}, onnxruntime {ort.__version__}, mediapipe {mp_version}.",
        "",
    ]
    with atomic_output_file(out, TOOL) as tmp:
        tmp.write_text("\n".join([*lines, "", stamp_line(), ""]), encoding="utf-8")
    print(f"wrote {out}")
    summary = {"command": command.strip(), "threads": args.threads, "goal_s": GOAL_S, "quick": bool(args.quick),
               "machine": machine_line(),
               "chains": [{"size": size_label, "detector": det, "detector_input": det_size, "pose_input": pose_size,
                           "path": path, "median_s": {k: float(np.median(v)) for k, v in res.items()},
                           "p90_s": float(np.percentile(res["whole"], 90))}
                          for size_label, det, det_size, pose_size, path, res, _ in rows if res is not None]}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "capture.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15, help="timed frames per handkit path")
    ap.add_argument("--mp-repeats", type=int, default=None, help="timed frames per MediaPipe setting (default 4x --repeats)")
    ap.add_argument("--warmup", type=int, default=3, help="untimed frames per path (>= the tracker's min_hits)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--gap-ms", type=float, default=100.0, help="untimed pause before each timed frame")
    ap.add_argument("--frames", type=int, default=8, help="rendered frames, played forth and back")
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "capture_latency.md")
    ap.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES), help="handkit chain sizes to time")
    ap.add_argument("--mp-sizes", type=int, nargs="*", default=list(MP_SIZES), choices=list(MP_SIZES),
                    help="MediaPipe frame sizes (none: skip MediaPipe)")
    ap.add_argument("--quick", action="store_true", help="smoke run: CPU preset only, 256 px MediaPipe, 2 frames a path")
    args = ap.parse_args()
    if args.quick:
        args.repeats, args.warmup, args.sizes, args.mp_sizes = 2, 2, ["cpu preset"], [256]
    args.mp_repeats = args.mp_repeats or (4 * args.repeats)
    warnings.filterwarnings("ignore")
    torch.set_num_threads(args.threads)
    settings = capture_settings()
    if args.warmup < settings["tracker"]["min_hits"]:
        ap.error(f"--warmup must be >= the tracker's min_hits ({settings['tracker']['min_hits']}) so every timed frame has records")
    load_start = os.getloadavg()
    start = time.perf_counter()
    seqs = {size: render_frames(size, args.frames) for size in sorted({FRAME_SIZE, *args.mp_sizes})}
    rows, mp_rows, models, notes = [], [], [], {}
    with tempfile.TemporaryDirectory(prefix="bench_capture-") as tmp:
        handkit_blocks(args, settings, seqs[FRAME_SIZE], Path(tmp), rows, models, notes)
    mp_status = ""
    if not args.mp_sizes:
        mp_status = "not timed in this run (--mp-sizes given none)."
    elif mediapipe_available():
        mediapipe_block(args, settings, seqs, mp_rows)
    else:
        mp_status = f"mediapipe is not importable in this environment ({INSTALL_HINT})."
        print(f"mediapipe: {mp_status}")
    write_report(args.out, args, rows, mp_rows, models, notes, mp_status, load_start, time.perf_counter() - start)


if __name__ == "__main__":
    main()
