"""The fixed benchmark settings that set the teleop scores (ROBOT.md §5), read back from a built model."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from handkit.teleop.robot.model import RobotModel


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


def check_benchmark(robot: RobotModel, expected: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`benchmark_settings` of ``robot``, checked against the configured ``expected`` values
    (keys it does not know are skipped; numbers compared to rtol 1e-6, strings exactly); raises
    naming the first setting where the config and the model differ."""
    got = benchmark_settings(robot)
    for key, value in expected.items():
        if key not in got:
            continue
        same = value == got[key] if isinstance(value, str) else np.allclose(value, got[key], rtol=1e-6, atol=1e-9)
        if not same:
            raise ValueError(f"benchmark.{key}: the config says {value}, the built model has {got[key]}")
    return got
