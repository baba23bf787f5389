"""Finger retargeting compared: f4 angle copy (paper A/B) vs fingertip (vector) retargeting, on the
box carry and the cup insertion driven by the scripted pilot, Baxter + two Inspire-like hands.

Run: ``python benchmarks/bench_retarget.py``. Writes ``reports/teleop_retarget.md``: per task and
mode the task result, the fingertip error (robot fingertips vs the pilot's, mapped into the robot
palm frame: :func:`handkit.teleop.retarget.fingertip_error_mm`), the finger mapping's wall time per
hand and frame (one core), and which hand links held the object (contact points per physics step).
The pilot's hands are the same in both modes: drawn so that f4 reproduces the task's keyframed hands.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.*

from benchmarks.machine import machine_line
from handkit.reports.stamp import stamp_line
from handkit.teleop.pilots import keyframe_pilot
from handkit.teleop.scenarios import TASKS
from handkit.teleop.scoring import finger_mapping_scores, score_run
from handkit.teleop.session import build_session

REPORTS = Path(__file__).resolve().parents[1] / "reports"
MODES = ("angles", "vector")


def link_group(link: str) -> str:
    return "palm" if link == "palm" else "thumb" if link.startswith("thumb") else "fingers"


def run(task: str, mode: str) -> dict:
    session = build_session("baxter_inspire", task)
    frames = keyframe_pilot(TASKS[task].keyframes_for(session.robot, session.start), session.mapping)
    session = dataclasses.replace(session, mapping=dataclasses.replace(session.mapping, mode=mode))
    mapper = session.mapper()
    mapper.finger_scores = True
    log = session.run(frames, mapper=mapper)
    result = TASKS[task].success(log)
    m = score_run(log, task_result=result.scores()) | finger_mapping_scores(mapper.finger_stats)
    groups: dict[str, float] = {}
    for key, value in m.items():
        if key.startswith("contacts/"):
            groups[link_group(key.rsplit("/", 1)[1])] = groups.get(link_group(key.rsplit("/", 1)[1]), 0.0) + value
    return m | {f"held_by/{g}": v for g, v in groups.items()}


def main() -> None:
    lines = [
        "# Finger retargeting: f4 angle copy vs fingertip (vector) retargeting",
        "",
        ("`python benchmarks/bench_retarget.py` — scripted pilot, Baxter + 2 Inspire-like hands, the fixed "
         "benchmark settings. fingertip error: mean distance between the robot's five fingertips and the pilot's "
         "(mapped into the robot palm frame by the open-hand similarity fit), over the mapped frames, both hands. "
         "time: wall time of the finger mapping per hand and frame, one core. held by: contact points between the "
         "object and the palm / thumb links / finger links per physics step, summed over both hands, over the run."),
        "",
        ("| task | finger mapping | success | time to success s | fingertip error mean mm | time mean ms | "
        "time p95 ms | time max ms | held by palm | held by thumb | held by fingers |"),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in ("box_carry", "cup_insertion"):
        for mode in MODES:
            m = run(task, mode)
            t = m.get("task/time_to_success_s")
            lines.append(
                f"| {task} | {mode} | {m['task/success']} | {'' if t is None else f'{t:.2f}'} | "
                f"{m['fingers/tip_err_mean_mm']:.1f} | {m['fingers/time_mean_ms']:.3f} | {m['fingers/time_p95_ms']:.3f} | "
                f"{m['fingers/time_max_ms']:.2f} | {m.get('held_by/palm', 0.0):.2f} | {m.get('held_by/thumb', 0.0):.2f} | "
                f"{m.get('held_by/fingers', 0.0):.2f} |")
            print(lines[-1], flush=True)
    lines += ["", machine_line()]
    if os.getloadavg()[0] > (os.cpu_count() or 1):
        lines.append("The load exceeded the cores during the run: the times are inflated.")
    lines.append("")
    REPORTS.mkdir(exist_ok=True)
    (REPORTS / "teleop_retarget.md").write_text("\n".join([*lines, "", stamp_line(), ""]))
    print(f"wrote {REPORTS / 'teleop_retarget.md'}")


if __name__ == "__main__":
    main()
