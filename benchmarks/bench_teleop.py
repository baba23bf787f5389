"""Teleop speed on one core: mapping + IK per control frame, and simulation speed x real time.

Run: ``python benchmarks/bench_teleop.py [--repeats 3]``. Writes ``reports/teleop_speed.md``:

- per-frame wall time of ``TeleopMapper.step`` + one ``DLSIK.solve`` per arm (the work between two
  camera frames, what ``handkit.teleop.sim.simulate`` logs as ``frame_compute_s``), median / p90 / max
  over the frames of a 10 s circle stream, for both robots (aim: 0.5 ms);
- the whole servo loop (mapping, IK, 2 ms physics steps, logging) as simulated seconds per wall
  second for the circle, box carry and cup insertion scenarios driven by the scripted pilot.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import json
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.*

from benchmarks.machine import machine_line
from handkit.reports.stamp import stamp_line
from handkit.teleop import sim
from handkit.teleop.pilots import keyframe_pilot, move_pilot
from handkit.teleop.scenarios import TASKS
from handkit.teleop.session import build_session
from handkit.teleop.sim import FRAME_RATE

REPORTS = Path(__file__).resolve().parents[1] / "reports"
RESULTS = Path(__file__).resolve().parent / "results"  # machine-readable, read by benchmarks/perf_report.py
ROBOTS = ("baxter_inspire", "ur5_inspire")


def frame_times_ms(robot_name: str, repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall ms per frame of a 10 s circle stream, over ``repeats`` passes: (mapping + IK of all
    arms, the mapping part alone)."""
    session = build_session(robot_name)
    robot, ik = session.robot, session.ik
    frames = move_pilot("circle", session.mapping, duration_s=10.0)
    dt = 1.0 / FRAME_RATE
    whole, mapping = [], []
    for _ in range(repeats):
        mapper = session.mapper()
        q = {a: robot.init_arm_q[a].copy() for a in robot.arms}
        for recs in frames:
            t0 = time.perf_counter()
            commands = mapper.step(recs)
            t1 = time.perf_counter()
            for a, c in commands.items():
                q[a] = ik.solve(a, q[a], c.pos, c.quat, max_delta=robot.max_joint_velocity[a] * dt).q
            whole.append(time.perf_counter() - t0)
            mapping.append(t1 - t0)
    return np.asarray(whole) * 1000.0, np.asarray(mapping) * 1000.0


class _TimedPhysics:
    """Stands in for the ``mujoco`` module inside :mod:`handkit.teleop.sim` during one run: every
    attribute is mujoco's, and ``mj_step`` adds its wall time to :attr:`seconds`."""

    def __init__(self):
        self.seconds = 0.0

    def __getattr__(self, name):
        return getattr(mujoco, name)

    def mj_step(self, model, data):
        t0 = time.perf_counter()
        mujoco.mj_step(model, data)
        self.seconds += time.perf_counter() - t0


def sim_speed(scenario: str, robot_name: str = "baxter_inspire", runs: int = 3) -> tuple[float, float, float]:
    """(simulated s, median wall s over ``runs``, the fraction of the wall time in ``mj_step``) of a
    scripted run of ``scenario`` through mapping, IK and physics."""
    task = TASKS.get(scenario)
    session = build_session(robot_name, scenario if task else None)
    if task:
        frames = keyframe_pilot(task.keyframes_for(session.robot, session.start), session.mapping)
    else:
        frames = move_pilot(scenario, session.mapping, duration_s=10.0)
    walls = []
    for _ in range(runs):
        t0 = time.perf_counter()
        log = session.run(frames)
        walls.append(time.perf_counter() - t0)
    timed = _TimedPhysics()  # one more run with mj_step timed: the physics' share of the wall time
    sim.mujoco = timed
    try:
        t0 = time.perf_counter()
        session.run(frames)
        timed_wall = time.perf_counter() - t0
    finally:
        sim.mujoco = mujoco
    return float(log.t[-1]), float(np.median(walls)), timed.seconds / timed_wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="passes over the 301-frame stream per robot")
    args = ap.parse_args()
    lines = [
        "# Teleop speed (one core)",
        "",
        (
            "`python benchmarks/bench_teleop.py` — mapping + IK per control frame (`TeleopMapper.step` + one "
            "`DLSIK.solve` per arm, 1 DLS iteration, warm start), over a 10 s circle stream at 30 Hz "
            f"({args.repeats} passes); aim <= 0.5 ms for both arms."
        ),
        "",
        "| robot | arms | frames | median ms | p90 ms | max ms | mapping alone, median ms |",
        "|---|---|---|---|---|---|---|",
    ]
    results = {"command": "python benchmarks/bench_teleop.py " + " ".join(sys.argv[1:]), "goal_frame_ms": 0.5,
               "goal_realtime": 10.0, "frames": {}, "sim": {}}
    for name in ROBOTS:
        ms, mapping_ms = frame_times_ms(name, args.repeats)
        arms = 2 if name == "baxter_inspire" else 1
        results["frames"][name] = {"arms": arms, "median_ms": float(np.median(ms)),
                                   "p90_ms": float(np.percentile(ms, 90)), "max_ms": float(ms.max()),
                                   "mapping_median_ms": float(np.median(mapping_ms))}
        lines.append(f"| {name} | {arms} | {ms.size} | {np.median(ms):.3f} | {np.percentile(ms, 90):.3f} | "
                     f"{ms.max():.3f} | {np.median(mapping_ms):.3f} |")
        print(lines[-1], flush=True)
    lines += [
        "",
        (
            "Servo loop speed: scripted pilot -> mapping -> IK -> MuJoCo at dt 2 ms with logging every step "
            "(`handkit.teleop.session.Session.run`), Baxter + 2 Inspire-like hands; wall s = median of 3 runs; "
            "*physics share* = the fraction of a fourth run's wall time spent in `mujoco.mj_step`, and *physics "
            "alone* the real-time factor that leaves (the ceiling with the rest of the loop free)."
        ),
        "",
        "| scenario | simulated s | wall s | x real time | physics share | physics alone, x real time |",
        "|---|---|---|---|---|---|",
    ]
    for scenario in ("circle", "box_carry", "cup_insertion"):
        sim_s, wall_s, physics = sim_speed(scenario)
        results["sim"][scenario] = {"simulated_s": sim_s, "wall_s": wall_s, "realtime": sim_s / wall_s,
                                    "physics_share": physics}
        lines.append(f"| {scenario} | {sim_s:.2f} | {wall_s:.2f} | {sim_s / wall_s:.1f} | {100 * physics:.0f} % | "
                     f"{sim_s / (wall_s * physics):.1f} |")
        print(lines[-1], flush=True)
    lines += ["", machine_line()]
    if os.getloadavg()[0] > (os.cpu_count() or 1):
        lines.append("The load exceeded the cores during the run: other processes shared them, which inflates "
                     "the p90 / max frame times and lowers the real-time factors; the medians are the robust figures.")
    lines.append("")
    REPORTS.mkdir(exist_ok=True)
    (REPORTS / "teleop_speed.md").write_text("\n".join([*lines, "", stamp_line(), ""]))
    print(f"wrote {REPORTS / 'teleop_speed.md'}")
    results["machine"] = machine_line()
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "teleop.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
