"""One ``handkit-teleop`` run (SPEC §6, ROBOT.md §5): build the session, play the pilot's stream
(:mod:`handkit.teleop.streams`) through the mapping, IK and MuJoCo, score it and write the run folder:
``config.yaml``, ``log.npz`` (:class:`handkit.teleop.simlog.SimLog`), ``metrics.json`` (``kind:
"teleop"``: scenario, pilot, mapping, the benchmark settings read back from the built model, and
:func:`handkit.teleop.scoring.score_run`), ``trajectory.png`` and, with ``render=true``, a few
``frame_NN.png`` of the robot."""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from handkit.metrics.record import write_metrics
from handkit.outputs import claim_run_dir
from handkit.teleop.mapping import MappingConfig
from handkit.teleop.pilots import gesture_schedule
from handkit.teleop.robot.inspire import hand_joint_targets
from handkit.teleop.robot.settings import check_benchmark
from handkit.teleop.scenarios import TASKS, ideal_path
from handkit.teleop.scoring import finger_mapping_scores, gesture_scores, score_run
from handkit.teleop.session import build_session
from handkit.teleop.simlog import LOG_FILE
from handkit.teleop.snapshots import render_snapshots, trajectory_plot
from handkit.teleop.streams import pilot_stream, reference_kp

log = logging.getLogger(__name__)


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
