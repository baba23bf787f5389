"""Servo / simulation loop: per-frame ArmCommands at 30 Hz -> IK -> arm + finger ctrl -> physics at dt 2 ms.

The log is a :class:`~handkit.teleop.simlog.SimLog` (one row per physics step, per-frame arrays,
clamp counts); positions in metres in the robot base frame, quaternions wxyz, joint angles in
radians. Per control frame an arm's ``frame_hold`` is 1 where it had no fresh command (the frame's
command was a hold, i.e. the pilot's hand was missing or invalid, or the frame named no command for
the arm), else 0: the scores' hand coverage (:func:`handkit.teleop.scoring.hand_coverage`).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping

import mujoco
import numpy as np

from handkit.rotations import rotmat_to_quat
from handkit.teleop.ik import DLSIK
from handkit.teleop.robot.model import RobotModel
from handkit.teleop.simlog import FRAME_FIELDS, ArmLog, ObjectLog, SimLog
from handkit.teleop.types import ArmCommand

FRAME_RATE = 30.0
COUNT_NAMES = ("joint_velocity_clamped", "joint_limit_clamped", "ik_step_capped", "missing_command", "hold_command")


def initial_commands(robot: RobotModel, ik: DLSIK) -> dict[str, ArmCommand]:
    """The TCP pose of each arm at the init pose with the hand open: the targets before any command."""
    commands = {}
    for arm in robot.arms:
        pos, quat = ik.fk(arm, robot.init_arm_q[arm])
        commands[arm] = ArmCommand(pos=pos, quat=quat, hand=np.zeros(6))
    return commands


#: The per-step log fields that hold the frame's command: recorded once per frame, repeated per step.
FRAME_TARGETS = ("pos_target", "quat_target", "pos_ik", "quat_ik", "hand_target", "arm_q_target")


def simulate(robot: RobotModel, frames: Iterable[Mapping[str, ArmCommand | None]], ik: DLSIK | None = None,
             frame_rate: float = FRAME_RATE) -> SimLog:
    """Run the servo loop over ``frames`` (one ``{arm: ArmCommand}`` per control frame) and return the log.

    A missing arm (or None) holds that arm's previous target. Drawing the next frame from ``frames``
    (e.g. a lazy mapping generator) is timed together with the IK of all arms as ``<arm>/frame_compute_s``.
    Per frame the IK takes ``ik.iterations`` DLS steps (default 1) from the previous IK solution, with
    the joint velocity clamped to the robot's limits over one frame period.
    """
    model = robot.model
    ik = ik or DLSIK(robot)
    data = robot.make_data()
    dt = model.opt.timestep
    frame_dt = 1.0 / frame_rate
    command = initial_commands(robot, ik)
    q_ik = {a: data.qpos[robot.arm_qpos[a]].copy() for a in robot.arms}
    ik_pose = {a: (command[a].pos, command[a].quat) for a in robot.arms}
    hand_target = {a: robot.set_hand(data, a, command[a].hand) for a in robot.arms}
    counts = dict.fromkeys(COUNT_NAMES, 0)
    t: list[float] = []
    frame_t: list[float] = []
    steps_per_frame: list[int] = []
    # per frame: what the arms were commanded (constant over the frame's physics steps)
    frame_rows = {a: {name: [] for name in FRAME_TARGETS + FRAME_FIELDS} for a in robot.arms}
    # per physics step: one copy of the whole state each (sliced per arm / object at the end)
    sites = [robot.tcp_site[a] for a in robot.arms]
    bodies = list(robot.objects.values())
    qpos_log, site_pos_log, site_rot_log, body_pos_log, body_quat_log = [], [], [], [], []
    pair_names = hand_object_pairs(robot)
    contact_names = sorted(set(pair_names.values()))
    pair_index = np.full((model.nbody, model.nbody), -1, np.int64)  # (body, body) -> contact_names index
    for (b1, b2), name in pair_names.items():
        pair_index[b1, b2] = contact_names.index(name)
    contact_hits: list[np.ndarray] = []  # per step with contacts: (ncon,) pair index or -1
    iterator = iter(frames)
    k = 0
    while True:
        start = time.perf_counter()
        try:
            frame = next(iterator)
        except StopIteration:
            break
        unknown = set(frame) - set(robot.arms)
        if unknown:
            raise ValueError(f"simulate: frame {k} names unknown arms {sorted(unknown)}; robot arms are {robot.arms}")
        held = {}
        for a in robot.arms:
            new = frame.get(a)
            if new is None:
                counts["missing_command"] += 1
            else:
                command[a] = new
                counts["hold_command"] += int(new.hold)
            held[a] = new is None or new.hold
            sol = ik.solve(a, q_ik[a], command[a].pos, command[a].quat,
                           max_delta=robot.max_joint_velocity[a] * frame_dt)
            counts["joint_velocity_clamped"] += int(sol.velocity_clamped)
            counts["joint_limit_clamped"] += int(sol.limit_clamped)
            counts["ik_step_capped"] += int(sol.step_capped)
            q_ik[a], ik_pose[a] = sol.q, (sol.pos, sol.quat)
        compute = time.perf_counter() - start
        for a in robot.arms:
            data.ctrl[robot.arm_actuators[a]] = q_ik[a]
            hand_target[a] = robot.set_hand(data, a, command[a].hand)
            row = frame_rows[a]
            for name, value in (("pos_target", command[a].pos), ("quat_target", command[a].quat),
                                ("pos_ik", ik_pose[a][0]), ("quat_ik", ik_pose[a][1]),
                                ("hand_target", hand_target[a]), ("arm_q_target", q_ik[a]),
                                ("frame_pos_target", command[a].pos), ("frame_compute_s", compute),
                                ("frame_hold", float(held[a]))):
                row[name].append(value)
        frame_t.append(data.time)
        n_steps = round((k + 1) * frame_dt / dt) - round(k * frame_dt / dt)
        steps_per_frame.append(n_steps)
        for _ in range(n_steps):
            mujoco.mj_step(model, data)
            t.append(data.time)
            qpos_log.append(data.qpos.copy())
            site_pos_log.append(data.site_xpos[sites])  # fancy indexing copies
            site_rot_log.append(data.site_xmat[sites])
            if bodies:
                body_pos_log.append(data.xpos[bodies])
                body_quat_log.append(data.xquat[bodies])
            if contact_names and data.ncon:
                pair = model.geom_bodyid[data.contact.geom]  # (ncon, 2) body ids
                contact_hits.append(pair_index[pair[:, 0], pair[:, 1]])
        k += 1
    if k == 0:
        raise ValueError("simulate: frames is empty")
    f64 = lambda value: np.asarray(value, dtype=np.float64)
    repeat = np.asarray(steps_per_frame)
    qpos, site_pos, site_rot = np.asarray(qpos_log), np.asarray(site_pos_log), np.asarray(site_rot_log)
    arms = {}
    for i, a in enumerate(robot.arms):
        rows = {name: f64(frame_rows[a][name]) for name in FRAME_FIELDS}
        rows |= {name: np.repeat(f64(frame_rows[a][name]), repeat, axis=0) for name in FRAME_TARGETS}
        rows |= {"pos_actual": site_pos[:, i], "quat_actual": rotmat_to_quat(site_rot[:, i].reshape(-1, 3, 3)),
                 "hand_actual": qpos[:, robot.hand_qpos[a]], "arm_q_actual": qpos[:, robot.arm_qpos[a]]}
        arms[a] = ArmLog(**{name: f64(value) for name, value in rows.items()})
    body_pos, body_quat = np.asarray(body_pos_log), np.asarray(body_quat_log)
    hits = np.concatenate(contact_hits) if contact_hits else np.zeros(0, np.int64)
    contact_counts = np.bincount(hits[hits >= 0], minlength=len(contact_names))
    return SimLog(
        t=f64(t),
        frame_t=f64(frame_t),
        arms=arms,
        objects={o: ObjectLog(f64(body_pos[:, j]), f64(body_quat[:, j])) for j, o in enumerate(robot.objects)},
        counts=counts,
        contacts={name: int(n) for name, n in zip(contact_names, contact_counts)},
    )


def hand_object_pairs(robot: RobotModel) -> dict[tuple[int, int], str]:
    """(body id, body id) -> ``"<object>/<arm>/<link>"`` for every scene object and hand link body
    (both orders): the contacts :func:`simulate` counts."""
    model, out = robot.model, {}
    for o, obj in robot.objects.items():
        for a in robot.arms:
            prefix = f"{a}_hand/"
            for b in range(model.nbody):
                name = model.body(b).name
                if name.startswith(prefix):
                    out[(obj, b)] = out[(b, obj)] = f"{o}/{a}/{name.removeprefix(prefix)}"
    return out
