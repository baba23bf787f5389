"""``handkit-teleop``: drive a simulated robot from a pilot stream and score it (SPEC §6, ROBOT.md §5).

    handkit-teleop scenario=circle pilot=scripted robot=baxter_inspire
    handkit-teleop -m mapping.kp=0.5,1,2
    handkit-teleop -m pilot.noise_mm=0,2,5 seed=0,1,2
    handkit-teleop scenario=box_carry pilot.dropouts='[{start_s: 3, end_s: 12}]'
    handkit-teleop pilot=recorded pilot.path=stream.jsonl
    handkit-teleop pilot=closed_loop pilot.ckpt_path=runs/.../checkpoints/last.ckpt [pilot.detector=det.ckpt]
    handkit-teleop pilot=capture pilot.source=clip.mp4 pilot.backend=mediapipe
    handkit-teleop scenario=gestures mapping.mode=semantic pilot=closed_loop pilot.classifier=cls.ckpt
    handkit-report teleop runs/teleop/multirun/<time> --out reports/

Per run it writes into ``paths.output_dir``: ``config.yaml``, ``log.npz`` (the simulation log,
:class:`handkit.teleop.simlog.SimLog`), ``metrics.json`` (``kind: "teleop"``: scenario, pilot, mapping, the benchmark
settings read back from the built model, and :func:`handkit.teleop.scoring.score_run`),
``trajectory.png`` and, with ``render=true``, a few ``frame_NN.png`` of the robot.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first mujoco import

import dataclasses
import json
import logging
import time
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from handkit.capture.classifier import load_classifier
from handkit.capture.estimators import load_detector, load_estimator, untrained_estimator
from handkit.capture.pipeline import open_capture_source, pipeline_from_settings
from handkit.capture.records import HandRecord, read_records, records_from_dataset
from handkit.config import CONF_DIR, register_resolvers
from handkit.data.schema import read_dataset
from handkit.inference import inference_path
from handkit.metrics.record import write_metrics
from handkit.outputs import claim_run_dir, exit_cleanly_on_sigterm
from handkit.reports.teleop import trajectory_plot
from handkit.teleop import closed_loop
from handkit.teleop.mapping import MappingConfig
from handkit.teleop.pilots import (
    Dropout,
    gesture_pilot,
    gesture_schedule,
    keyframe_pilot,
    move_pilot,
    perturb_stream,
)
from handkit.teleop.robot.inspire import hand_joint_targets
from handkit.teleop.robot.settings import check_benchmark
from handkit.teleop.scenarios import TASKS, ideal_path
from handkit.teleop.scoring import check_scoreable, finger_mapping_scores, gesture_scores, score_run
from handkit.teleop.session import Session, build_session
from handkit.teleop.simlog import LOG_FILE
from handkit.teleop.snapshots import render_snapshots

log = logging.getLogger(__name__)
register_resolvers()

PILOTS = ("scripted", "recorded", "dataset", "closed_loop", "capture")
Stream = list[list[HandRecord]]


def dropouts_of(pilot: DictConfig) -> tuple[list[Dropout], list[tuple[float, float]]]:
    """``pilot.dropouts`` (list of Dropout fields) and ``pilot.swaps`` (list of [start_s, end_s])."""
    drops = []
    for k, d in enumerate(OmegaConf.to_container(pilot.dropouts, resolve=True)):
        try:
            drops.append(Dropout(**d))
        except TypeError as e:
            raise ValueError(f"pilot.dropouts[{k}]: {e}; expected keys start_s, end_s, kind, side") from e
    swaps = []
    for k, s in enumerate(OmegaConf.to_container(pilot.swaps, resolve=True)):
        if len(s) != 2 or not s[1] > s[0]:
            raise ValueError(f"pilot.swaps[{k}]: expected [start_s, end_s] with end_s > start_s, got {s}")
        swaps.append((float(s[0]), float(s[1])))
    return drops, swaps


def reference_kp(pilot: DictConfig) -> np.ndarray:
    """``pilot.reference_kp`` (a scalar or 3 per-axis gains) as an array: the position gain the scripted
    stream is drawn for."""
    value = pilot.reference_kp
    return np.asarray(OmegaConf.to_container(value) if OmegaConf.is_config(value) else value, dtype=np.float64)


def pilot_stream(cfg: DictConfig, session: Session) -> tuple[Stream, dict[str, Any]]:
    """The pilot's hand stream for this scenario, disturbed as ``cfg.pilot`` says, and for the
    closed loop the perception summary (else an empty dict)."""
    p, sc, fps = cfg.pilot, cfg.scenario, float(cfg.benchmark.frame_rate)
    drops, swaps = dropouts_of(p)
    if p.name not in PILOTS:
        raise ValueError(f"pilot.name must be one of {PILOTS}, got {p.name!r}")
    if p.name in ("scripted", "closed_loop"):
        reference = dataclasses.replace(session.mapping, kp=reference_kp(p))
    if sc.kind == "gestures" and p.name not in ("scripted", "closed_loop"):
        raise ValueError(f"scenario=gestures is drawn by pilot=scripted (true gestures) or pilot=closed_loop "
                         f"(classified), not pilot={p.name}")
    if p.name == "closed_loop" and p.get("classifier") and sc.kind != "gestures":
        raise ValueError("pilot.classifier is used by scenario=gestures only; the move scenarios estimate poses")
    if p.name == "scripted":
        if sc.kind == "gestures":
            return gesture_pilot(list(sc.gestures), sc.segment_s, reference, fps, p.noise_mm, p.jitter_s, drops,
                                 swaps, cfg.seed), {}
        if sc.kind == "move":
            return move_pilot(sc.shape, reference, sc.duration_s, sc.radius_m, sc.period_s, p.gesture, fps,
                              p.noise_mm, p.jitter_s, drops, swaps, cfg.seed), {}
        keyframes = TASKS[sc.name].keyframes_for(session.robot, session.start)
        # the pilot's hands are drawn so that f4 (angles) reproduces the keyframes' hands; another
        # finger mode (vector) then maps the same human hands its own way
        drawn = dataclasses.replace(reference, mode="angles")
        return keyframe_pilot(keyframes, drawn, fps, p.noise_mm, p.jitter_s, drops, swaps, cfg.seed), {}
    perception: dict[str, Any] = {}
    if p.name == "recorded":
        _, frames = read_records(p.path, fps=fps)  # played by frame index at the loop's rate
    elif p.name == "dataset":
        frames = records_from_dataset(read_dataset(p.root), fps, p.split, p.sequence, p.unknown_side)
    elif p.name == "capture":
        frames, perception = captured_stream(OmegaConf.to_container(p, resolve=True), fps)
    elif sc.kind == "gestures":
        frames, perception = classified_gesture_stream(cfg, reference)
    else:
        if sc.kind != "move":
            raise ValueError(f"pilot=closed_loop renders the move paths only, not scenario={sc.name}")
        truth = move_pilot(sc.shape, reference, sc.duration_s, sc.radius_m, sc.period_s, p.gesture, fps)
        check_scoreable(len(truth), fps, float(cfg.benchmark.warmup_s), f"pilot={p.name}: scenario={sc.name}")
        execution = inference_path(p.precision, p.channels_last, "pilot")
        estimator = (load_estimator(p.ckpt_path, execution.precision, "pilot.ckpt_path", execution.channels_last)
                     if p.ckpt_path else untrained_estimator(cfg.seed))
        detector = (load_detector(p.detector, precision=execution.precision, channels_last=execution.channels_last)
                    if p.detector else None)
        seq = closed_loop.render_sequence(truth, p.gesture, p.image_size, cfg.seed)
        frames, errors = closed_loop.perceive_sequence(seq, estimator, p.gesture, p.depth_window, p.depth_gap_mm,
                                                       detector=detector, wrist_from=p.wrist_from)
        perception = {"perception": "trained" if estimator.trained else "untrained", "network": estimator.source,
                      "inference": str(estimator.inference), "boxes": detector.source if detector else "rendered masks",
                      "errors": errors}
    if not frames:
        raise ValueError(f"pilot={p.name}: the stream holds no frame")
    check_scoreable(len(frames), fps, float(cfg.benchmark.warmup_s), f"pilot={p.name}: the stream")
    return perturb_stream(frames, np.random.default_rng(cfg.seed), p.noise_mm, drops, swaps), perception


def classified_gesture_stream(cfg: DictConfig, reference: MappingConfig) -> tuple[Stream, dict[str, Any]]:
    """``pilot=closed_loop`` on ``scenario=gestures``: the gesture pilot rendered as RGB-D frames,
    each hand's gesture classified by HandClasNet (``pilot.classifier``), and the summary."""
    p, sc, fps = cfg.pilot, cfg.scenario, float(cfg.benchmark.frame_rate)
    if not p.get("classifier"):
        raise ValueError("scenario=gestures with pilot=closed_loop needs pilot.classifier=<a HandClasNet checkpoint "
                         "or ONNX file> (handkit-train experiment=cls_handclasnet trains one)")
    execution = inference_path(p.precision, p.channels_last, "pilot")
    classifier = load_classifier(p.classifier, p.precision, p.channels_last, "pilot.classifier")
    missing = sorted(set(sc.gestures) - set(classifier.classes))
    if missing:
        raise ValueError(f"pilot.classifier={p.classifier}: its classes {list(classifier.classes)} lack the scenario's "
                         f"gestures {missing}; train it on a class set holding them (data.classes=table2 or synth_presets)")
    truth = gesture_pilot(list(sc.gestures), sc.segment_s, reference, fps)
    check_scoreable(len(truth), fps, float(cfg.benchmark.warmup_s), f"pilot={p.name}: scenario={sc.name}")
    detector = (load_detector(p.detector, precision=execution.precision, channels_last=execution.channels_last)
                if p.detector else None)
    seq = closed_loop.render_sequence(truth, None, p.image_size, cfg.seed)
    frames, summary = closed_loop.classify_sequence(seq, classifier, detector)
    return frames, {"perception": "gestures classified", "network": str(p.classifier),
                    "inference": "onnx" if classifier.source.endswith(".onnx") else str(classifier.inference),
                    "boxes": detector.source if detector else "rendered masks", "errors": summary}


def captured_stream(settings: dict[str, Any], fps: float) -> tuple[Stream, dict[str, Any]]:
    """``pilot=capture``: the source run through the capture chain, frame by frame, into a stream
    played by frame index at the loop's ``fps`` (a source of another rate is refused, as a recorded
    stream of another rate is), and the capture summary."""
    source, frames, _ = open_capture_source(settings["source"], fps, settings["max_frames"])
    if abs(float(source.fps) - fps) > 1e-6 * fps:
        raise ValueError(f"pilot.source: {settings['source']} runs at {source.fps:g} frames/s but the loop plays "
                         f"at {fps:g} (benchmark.frame_rate); set benchmark.frame_rate={source.fps:g} or resample")
    pipeline = pipeline_from_settings(settings, fps)
    start = time.perf_counter()
    stream = [records for _, records, _ in pipeline.stream(frames)]
    summary = pipeline.summary(time.perf_counter() - start)
    seen = sum(summary["records"].values())
    log.info("pilot=capture: %d frames, %d hand records (left %d, right %d), %.1f frames/s", summary["frames"], seen,
             summary["records"]["left"], summary["records"]["right"], summary["fps"])
    return stream, {"perception": "capture", "network": summary["backend"], "source": source.describe(),
                    "errors": {"hands_estimated": seen, "capture_fps": summary["fps"],
                               **{f"capture_ms/{k}": v for k, v in summary["ms_per_frame"].items()}}}


def capture_to_tcp_latency(metrics: dict[str, Any]) -> dict[str, float]:
    """``capture_to_tcp_ms``: the end-to-end latency a live system would have, capture -> command ->
    TCP: the perception's wall time per frame (``perception/ms_per_frame``, or the capture chain's
    stages summed) + the mapping and IK's (``processing_mean_ms``) + the best-fit delay of the TCP
    behind the pilot's path (``e2e_latency_ms``: filter lag and servo lag, on the simulated clock,
    which does not wait for computation). Empty when a part is unknown (no perception, no path)."""
    perceive = metrics.get("perception/ms_per_frame")
    if perceive is None:
        stages = [v for k, v in metrics.items() if k.startswith("perception/capture_ms/")]
        perceive = float(sum(stages)) if stages else None
    if perceive is None or metrics.get("e2e_latency_ms") is None:
        return {}
    return {"capture_to_tcp_ms": float(perceive) + float(metrics["processing_mean_ms"]) + float(metrics["e2e_latency_ms"])}


def teleop(cfg: DictConfig) -> dict[str, Any]:
    """One teleop run: build the session, map and simulate the pilot stream, score, write the outputs."""
    out_dir = claim_run_dir(cfg.paths.output_dir, "handkit-teleop")
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    sc, p = cfg.scenario, cfg.pilot
    if sc.kind not in ("move", "task", "gestures") or (sc.kind == "task" and sc.name not in TASKS):
        raise ValueError(f"scenario: kind must be 'move', 'gestures' or 'task' (one of {sorted(TASKS)}), got "
                         f"{sc.kind}/{sc.name}")
    ik_options = OmegaConf.to_container(cfg.benchmark.ik, resolve=True)
    mapping = MappingConfig.from_dict(OmegaConf.to_container(cfg.mapping, resolve=True))
    if sc.kind == "gestures" and mapping.mode != "semantic":
        raise ValueError(f"scenario={sc.name} scores the semantic mode (gesture -> stored posture), but mapping.mode="
                         f"{mapping.mode}; add mapping.mode=semantic (or mapping=paper_b)")
    session = build_session(cfg.robot.name, sc.name if sc.kind == "task" else None, mapping, ik_options)
    robot = session.robot
    bench = check_benchmark(robot, {**OmegaConf.to_container(cfg.benchmark, resolve=True),
                                    "arm_kp": list(cfg.robot.arm_kp)})
    frames, perception = pilot_stream(cfg, session)
    fps = float(cfg.benchmark.frame_rate)
    wall = time.perf_counter()
    mapper = session.mapper()
    mapper.finger_scores = True
    sim_log = session.run(frames, frame_rate=fps, mapper=mapper)
    wall = time.perf_counter() - wall
    frame_t = sim_log.frame_t
    bench |= {"frame_rate": round(float((len(frame_t) - 1) / (frame_t[-1] - frame_t[0])), 6),
              "warmup_s": float(cfg.benchmark.warmup_s), "ik": ik_options}
    task_result, details = None, {}
    if sc.kind == "task":
        result = TASKS[sc.name].success(sim_log)
        task_result, details = result.scores(), result.details
    ideal = None  # the pilot's path is known for the scripted / closed-loop move streams only
    if sc.kind == "move" and p.name in ("scripted", "closed_loop"):
        gain = np.asarray(mapping.kp) / np.broadcast_to(reference_kp(p), (3,))
        ideal = ideal_path(session.start, mapping.arms, sc.shape, sc.period_s, sc.radius_m, gain, len(frames), fps)
    if sc.kind == "gestures":  # the hands hold still: the ideal path is the start
        ideal = {a: np.repeat(session.start[a].pos[None], len(frames), axis=0) for a in mapping.arms}
    metrics = score_run(sim_log, cfg.benchmark.warmup_s, ideal, task_result)
    metrics |= finger_mapping_scores(mapper.finger_stats)
    if sc.kind == "gestures":
        shown = gesture_schedule(list(sc.gestures), sc.segment_s, np.arange(len(frames)) / fps)
        postures = {g: hand_joint_targets(np.asarray(mapping.postures[g].hand)) for g in set(shown)
                    if g in mapping.postures}
        metrics |= gesture_scores(sim_log, shown, frames, postures, sc.settle_s)
    metrics |= {f"perception/{k}": v for k, v in perception.get("errors", {}).items()}
    metrics |= capture_to_tcp_latency(metrics)
    if metrics.get("coverage") == 0.0:
        log.warning("pilot=%s: no control frame had a usable hand (coverage 0); the robot only held its start "
                    "pose, so its tracking error says nothing about teleoperation", p.name)
    sim_log.save(out_dir / LOG_FILE)
    trajectory_plot(sim_log, out_dir / "trajectory.png", title=f"{sc.name}: {p.name} pilot, {robot.name}")
    frames_png = render_snapshots(robot, sim_log, out_dir, cfg.render_frames, *cfg.render_size) if cfg.render else []
    record = {
        "kind": "teleop",
        "task": "teleop",
        "experiment": sc.name,
        "scenario": sc.name,
        "pilot": p.name,
        "pilot_settings": OmegaConf.to_container(p, resolve=True),
        "disturbance": {k: OmegaConf.to_container(p, resolve=True).get(k)
                        for k in ("noise_mm", "jitter_s", "dropouts", "swaps")},
        "robot": robot.name,
        "mapping": json.loads(json.dumps(dataclasses.asdict(mapping))),  # tuples -> lists, as in the file
        "benchmark": bench,
        "metrics": metrics,
        "summary": {
            "frames": len(frames),
            "sim_seconds": float(sim_log.t[-1]),
            "wall_seconds": round(wall, 3),
            "realtime_factor": float(sim_log.t[-1] / wall),
            "task_details": details,
            "rendered_frames": [path.name for path in frames_png],
            "seed": int(cfg.seed),
        },
    }
    if perception:
        record["perception"] = perception["perception"]
        record["perception_network"] = perception["network"]
        if "inference" in perception:
            record["perception_inference"] = perception["inference"]
    write_metrics(out_dir, record)
    log.info("%s / %s / %s: track mean %.2f mm, latency %.0f ms%s", sc.name, p.name, robot.name,
             metrics["track_mean_mm"], metrics["latency_ms"],
             "" if task_result is None else f", success {task_result['success']}")
    return record


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="teleop")
def main(cfg: DictConfig) -> None:
    exit_cleanly_on_sigterm()
    teleop(cfg)


if __name__ == "__main__":
    main()
