"""``handkit-teleop``: drive a simulated robot from a pilot stream and score it (SPEC §6, ROBOT.md §5).

    handkit-teleop scenario=circle pilot=scripted robot=baxter_inspire
    handkit-teleop -m mapping.kp=0.5,1,2
    handkit-teleop -m pilot.noise_mm=0,2,5 seed=0,1,2
    handkit-teleop scenario=box_carry pilot.dropouts='[{start_s: 3, end_s: 12}]'
    handkit-teleop pilot=recorded pilot.path=stream.jsonl
    handkit-teleop pilot=closed_loop pilot.ckpt_path=runs/.../checkpoints/last.ckpt
    handkit-report teleop runs/teleop/multirun/<time> --out reports/

Per run it writes into ``paths.output_dir``: ``config.yaml``, ``log.npz`` (the simulation log,
``handkit.teleop.sim``), ``metrics.json`` (``kind: "teleop"``: scenario, pilot, mapping, the benchmark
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
from pathlib import Path
from typing import Any

import cv2
import hydra
import mujoco
import numpy as np
from omegaconf import DictConfig, OmegaConf

from handkit.cli.common import CONF_DIR, register_resolvers
from handkit.data.schema import read_dataset
from handkit.metrics.record import write_metrics
from handkit.outputs import claim_run_dir, exit_cleanly_on_sigterm
from handkit.pipeline.records import HandRecord, read_records, records_from_dataset
from handkit.reports.teleop import LOG_FILE, trajectory_plot
from handkit.teleop import closed_loop, scenarios
from handkit.teleop.ik import DLSIK
from handkit.teleop.mapping import MappingConfig, TeleopMapper
from handkit.teleop.pilots import Dropout, keyframe_pilot, move_pilot, perturb_stream
from handkit.teleop.robot import RobotModel, build_robot
from handkit.teleop.scoring import check_scoreable, score_run
from handkit.teleop.sim import initial_commands, save_log, simulate
from handkit.teleop.types import ArmCommand

log = logging.getLogger(__name__)
register_resolvers()

PILOTS = ("scripted", "recorded", "dataset", "closed_loop")
#: Task scenarios: (keyframe script from the start poses, ROBOT.md §5 success rule).
TASKS = {
    "box_carry": (scenarios.box_carry_keyframes, scenarios.box_carry_success),
    "cup_insertion": (scenarios.cup_insertion_keyframes, scenarios.cup_insertion_success),
}
Stream = list[list[HandRecord]]


def benchmark_settings(robot: RobotModel) -> dict[str, Any]:
    """The score-setting physics of the built model: timestep, cone, impratio, noslip iterations,
    gravity compensation of the robot bodies, arm servo kp / kv (per joint, equal for every arm),
    finger servo kp, and condim / friction of the hand and object geoms. Raises if a setting that
    should be uniform is not."""
    m = robot.model

    def uniform(name: str, values) -> Any:
        distinct = np.unique(np.round(np.asarray(values, dtype=np.float64), 9), axis=0)
        if len(distinct) != 1:
            raise ValueError(f"benchmark.{name}: the built model is not uniform, it has {distinct.tolist()}")
        return distinct[0].tolist()

    arm_act = np.stack([robot.arm_actuators[a] for a in robot.arms])  # (arms, n_arm)
    hand_act = np.concatenate([robot.hand_actuators[a] for a in robot.arms])
    joints = m.actuator_trnid[np.concatenate([arm_act.ravel(), hand_act]), 0]
    prefixes = tuple(f"{a}_hand/" for a in robot.arms)
    contact_bodies = set(robot.objects.values()) | {
        b for b in range(m.nbody) if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "").startswith(prefixes)
    }
    geoms = [g for g in range(m.ngeom)
             if m.geom_bodyid[g] in contact_bodies and (m.geom_contype[g] or m.geom_conaffinity[g])]
    return {
        "robot": robot.name,
        "timestep": float(m.opt.timestep),
        "cone": mujoco.mjtCone(m.opt.cone).name.removeprefix("mjCONE_").lower(),
        "impratio": float(m.opt.impratio),
        "noslip_iterations": int(m.opt.noslip_iterations),
        "gravcomp": uniform("gravcomp", m.body_gravcomp[m.jnt_bodyid[joints]]),
        "arm_kp": uniform("arm_kp", m.actuator_gainprm[arm_act, 0]),
        "arm_kv": uniform("arm_kv", -m.actuator_biasprm[arm_act, 2]),
        "finger_kp": uniform("finger_kp", m.actuator_gainprm[hand_act, 0]),
        "contact_condim": int(uniform("contact_condim", m.geom_condim[geoms])),
        "contact_friction": uniform("contact_friction", m.geom_friction[geoms]),
    }


def check_benchmark(cfg: DictConfig, robot: RobotModel) -> dict[str, Any]:
    """:func:`benchmark_settings` of ``robot``, checked against ``cfg.benchmark`` and ``cfg.robot.arm_kp``;
    raises naming the first setting where the config and the model differ."""
    got = benchmark_settings(robot)
    want = {k: v for k, v in OmegaConf.to_container(cfg.benchmark, resolve=True).items() if k in got}
    want["arm_kp"] = list(cfg.robot.arm_kp)
    for key, value in want.items():
        same = value == got[key] if isinstance(value, str) else np.allclose(value, got[key], rtol=1e-6, atol=1e-9)
        if not same:
            raise ValueError(f"benchmark.{key}: the config says {value}, the built model has {got[key]}")
    return got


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


def task_keyframes(cfg: DictConfig, robot: RobotModel, start: dict[str, ArmCommand]) -> scenarios.Keyframes:
    name = cfg.scenario.name
    if name == "box_carry" and set(robot.arms) != {"left", "right"}:
        raise ValueError(f"scenario=box_carry needs a left and a right arm; robot {robot.name} has {robot.arms}")
    return TASKS[name][0](start)


def pilot_stream(cfg: DictConfig, robot: RobotModel, mapping: MappingConfig,
                 start: dict[str, ArmCommand]) -> tuple[Stream, dict[str, Any]]:
    """The pilot's hand stream for this scenario, disturbed as ``cfg.pilot`` says, and for the
    closed loop the perception summary (else an empty dict)."""
    p, sc, fps = cfg.pilot, cfg.scenario, float(cfg.benchmark.frame_rate)
    drops, swaps = dropouts_of(p)
    if p.name not in PILOTS:
        raise ValueError(f"pilot.name must be one of {PILOTS}, got {p.name!r}")
    if p.name in ("scripted", "closed_loop"):
        reference = dataclasses.replace(mapping, kp=reference_kp(p))
    if p.name == "scripted":
        if sc.kind == "move":
            return move_pilot(sc.shape, reference, sc.duration_s, sc.radius_m, sc.period_s, p.gesture, fps,
                              p.noise_mm, p.jitter_s, drops, swaps, cfg.seed), {}
        return keyframe_pilot(task_keyframes(cfg, robot, start), reference, fps, p.noise_mm, p.jitter_s, drops,
                              swaps, cfg.seed), {}
    perception: dict[str, Any] = {}
    if p.name == "recorded":
        _, frames = read_records(p.path, fps=fps)  # played by frame index at the loop's rate
    elif p.name == "dataset":
        frames = records_from_dataset(read_dataset(p.root), fps, p.split, p.sequence, p.unknown_side)
    else:
        if sc.kind != "move":
            raise ValueError(f"pilot=closed_loop renders the move paths only, not scenario={sc.name}")
        truth = move_pilot(sc.shape, reference, sc.duration_s, sc.radius_m, sc.period_s, p.gesture, fps)
        check_scoreable(len(truth), fps, float(cfg.benchmark.warmup_s), f"pilot={p.name}: scenario={sc.name}")
        estimator = (closed_loop.load_estimator(p.ckpt_path) if p.ckpt_path
                     else closed_loop.untrained_estimator(cfg.seed))
        seq = closed_loop.render_sequence(truth, p.gesture, p.image_size, cfg.seed)
        frames, errors = closed_loop.perceive_sequence(seq, estimator, p.gesture, p.depth_window, p.depth_gap_mm)
        perception = {"perception": "trained" if estimator.trained else "untrained", "network": estimator.source,
                      "errors": errors}
    if not frames:
        raise ValueError(f"pilot={p.name}: the stream holds no frame")
    check_scoreable(len(frames), fps, float(cfg.benchmark.warmup_s), f"pilot={p.name}: the stream")
    return perturb_stream(frames, np.random.default_rng(cfg.seed), p.noise_mm, drops, swaps), perception


def ideal_path(cfg: DictConfig, start: dict[str, ArmCommand], mapping: MappingConfig,
               n_frames: int) -> dict[str, np.ndarray] | None:
    """The ideal human-scaled robot path (F, 3) m per mapped arm at the control frames of a move
    scenario with a scripted or closed-loop pilot: the scenario path drawn for ``pilot.reference_kp``,
    scaled per axis by ``mapping.kp / reference_kp``. None otherwise (a recorded hand has no known path)."""
    sc = cfg.scenario
    if sc.kind != "move" or cfg.pilot.name not in ("scripted", "closed_loop"):
        return None
    t = np.arange(n_frames) / float(cfg.benchmark.frame_rate)
    gain = np.asarray(mapping.kp) / np.broadcast_to(reference_kp(cfg.pilot), (3,))
    return {a: start[a].pos + gain * scenarios.move_targets(np.zeros(3), a, sc.shape, t, sc.period_s, sc.radius_m)
            for a in mapping.arms}


def render_snapshots(robot: RobotModel, sim_log: dict[str, np.ndarray], out_dir: Path, count: int,
                     width: int, height: int) -> list[Path]:
    """``count`` PNG frames of the robot (and objects) at evenly spaced logged times, replayed from the
    log's joint angles and object poses; returns [] with a warning when no GL context is available."""
    try:
        renderer = mujoco.Renderer(robot.model, height, width)
    except (mujoco.FatalError, RuntimeError, ImportError, AttributeError) as e:  # no EGL / OSMesa / display
        # (without libOSMesa, PyOpenGL fails with an AttributeError); rendering is optional
        log.warning("render skipped: no headless GL context (MUJOCO_GL=%s): %s", os.environ.get("MUJOCO_GL"), e)
        return []
    model, data = robot.model, robot.make_data()
    camera = mujoco.MjvCamera()
    camera.lookat[:] = (0.55, 0.0, 0.0)
    camera.distance, camera.azimuth, camera.elevation = 2.0, 180.0, -20.0
    paths = []
    try:
        for n, k in enumerate(np.linspace(0, len(sim_log["t"]) - 1, count).astype(int)):
            for a in robot.arms:
                data.qpos[robot.arm_qpos[a]] = sim_log[f"{a}/arm_q_actual"][k]
                data.qpos[robot.hand_qpos[a]] = sim_log[f"{a}/hand_actual"][k]
            for name, body in robot.objects.items():
                if model.body_jntadr[body] >= 0:
                    adr = model.jnt_qposadr[model.body_jntadr[body]]
                    data.qpos[adr: adr + 7] = np.concatenate([sim_log[f"objects/{name}/pos"][k],
                                                             sim_log[f"objects/{name}/quat"][k]])
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            path = out_dir / f"frame_{n:02d}.png"
            cv2.imwrite(str(path), cv2.cvtColor(renderer.render(), cv2.COLOR_RGB2BGR))
            paths.append(path)
    finally:
        renderer.close()
    return paths


def teleop(cfg: DictConfig) -> dict[str, Any]:
    """One teleop run: build the robot and scene, map the pilot stream, simulate, score, write the outputs."""
    out_dir = claim_run_dir(cfg.paths.output_dir, "handkit-teleop")
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    sc = cfg.scenario
    if sc.kind not in ("move", "task") or (sc.kind == "task" and sc.name not in TASKS):
        raise ValueError(f"scenario: kind must be 'move' or 'task' (one of {sorted(TASKS)}), got {sc.kind}/{sc.name}")
    robot = build_robot(cfg.robot.name, sc.name if sc.kind == "task" else None)
    bench = check_benchmark(cfg, robot)
    ik = DLSIK(robot, **OmegaConf.to_container(cfg.benchmark.ik, resolve=True))
    mapping = MappingConfig.from_dict(OmegaConf.to_container(cfg.mapping, resolve=True))
    unknown = set(mapping.arms) - set(robot.arms)
    if unknown:
        raise ValueError(f"mapping.arms: {sorted(unknown)} not on robot {robot.name} (arms {robot.arms})")
    start = initial_commands(robot, ik)
    frames, perception = pilot_stream(cfg, robot, mapping, start)
    mapper = TeleopMapper(mapping, initial={a: start[a] for a in mapping.arms})
    fps = float(cfg.benchmark.frame_rate)
    wall = time.perf_counter()
    sim_log = simulate(robot, (mapper.step(f) for f in frames), ik=ik, frame_rate=fps)
    wall = time.perf_counter() - wall
    sim_log |= {f"counts/mapping_{k}": np.int64(v) for k, v in mapper.counts.items()}
    frame_t = sim_log["frame_t"]
    bench |= {"frame_rate": round(float((len(frame_t) - 1) / (frame_t[-1] - frame_t[0])), 6),
              "warmup_s": float(cfg.benchmark.warmup_s),
              "ik": OmegaConf.to_container(cfg.benchmark.ik, resolve=True)}
    task_result, details = None, {}
    if sc.kind == "task":
        result = TASKS[sc.name][1](sim_log)
        when = result.time_to_success
        task_result = {"success": result.success, "time_to_success_s": float(when) if np.isfinite(when) else None}
        details = result.details
    metrics = score_run(sim_log, cfg.benchmark.warmup_s, ideal_path(cfg, start, mapping, len(frames)), task_result)
    metrics |= {f"perception/{k}": v for k, v in perception.get("errors", {}).items()}
    if metrics.get("coverage") == 0.0:
        log.warning("pilot=%s: no control frame had a usable hand (coverage 0); the robot only held its start "
                    "pose, so its tracking error says nothing about teleoperation", cfg.pilot.name)
    save_log(sim_log, out_dir / LOG_FILE)
    trajectory_plot(sim_log, out_dir / "trajectory.png", title=f"{sc.name}: {cfg.pilot.name} pilot, {robot.name}")
    frames_png = render_snapshots(robot, sim_log, out_dir, cfg.render_frames, *cfg.render_size) if cfg.render else []
    record = {
        "kind": "teleop",
        "task": "teleop",
        "experiment": sc.name,
        "scenario": sc.name,
        "pilot": cfg.pilot.name,
        "disturbance": {k: OmegaConf.to_container(cfg.pilot, resolve=True).get(k)
                        for k in ("noise_mm", "jitter_s", "dropouts", "swaps")},
        "robot": robot.name,
        "mapping": json.loads(json.dumps(dataclasses.asdict(mapping))),  # tuples -> lists, as in the file
        "benchmark": bench,
        "metrics": metrics,
        "summary": {
            "frames": len(frames),
            "sim_seconds": float(sim_log["t"][-1]),
            "wall_seconds": round(wall, 3),
            "realtime_factor": float(sim_log["t"][-1] / wall),
            "task_details": details,
            "rendered_frames": [p.name for p in frames_png],
            "seed": int(cfg.seed),
        },
    }
    if perception:
        record["perception"] = perception["perception"]
        record["perception_network"] = perception["network"]
    write_metrics(out_dir, record)
    log.info("%s / %s / %s: track mean %.2f mm, latency %.0f ms%s", sc.name, cfg.pilot.name, robot.name,
             metrics["track_mean_mm"], metrics["latency_ms"],
             "" if task_result is None else f", success {task_result['success']}")
    return record


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="teleop")
def main(cfg: DictConfig) -> None:
    exit_cleanly_on_sigterm()
    teleop(cfg)


if __name__ == "__main__":
    main()
