"""``build_robot``: compose an arm model, Inspire-like hands and an optional task scene into one MuJoCo model.

Physics settings that set the teleop scores (ROBOT.md §5): dt 2 ms, elliptic cones, impratio 10,
noslip iterations, gravity compensation on every robot body, condim 4 on hand / object geoms.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from handkit.teleop.robot import baxter, ur5
from handkit.teleop.robot import scene as scenes
from handkit.teleop.robot.inspire import HAND_JOINTS, add_inspire_hand, copy_matrix, hand_joint_targets

TIMESTEP = 0.002
IMPRATIO = 10.0
NOSLIP_ITERATIONS = 8

ROBOTS = {
    "baxter_inspire": (baxter.add_baxter, baxter.ARM_JOINTS, baxter.INIT_QPOS, baxter.ARM_MAX_VELOCITY, baxter.FLOOR_Z),
    "ur5_inspire": (ur5.add_ur5, ur5.ARM_JOINTS, ur5.INIT_QPOS, ur5.ARM_MAX_VELOCITY, ur5.FLOOR_Z),
}


@dataclass
class RobotModel:
    """A compiled robot (+ scene) with the index maps teleop needs.

    Per arm ``a``: ``arm_qpos[a]`` / ``arm_dof[a]`` (n_arm,) qpos / dof addresses of the arm joints,
    ``arm_actuators[a]`` (n_arm,) actuator ids, ``arm_range[a]`` (n_arm, 2) rad, ``max_joint_velocity[a]``
    (n_arm,) rad/s, ``hand_qpos[a]`` / ``hand_actuators[a]`` (12,) in HAND_JOINTS order, ``tcp_site[a]`` site id.
    ``hand_copy`` (12, 6) is the Inspire copy map; ``objects`` maps scene object name -> body id.
    """

    name: str
    scene: str | None
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    arms: tuple[str, ...]
    arm_qpos: dict[str, np.ndarray]
    arm_dof: dict[str, np.ndarray]
    arm_actuators: dict[str, np.ndarray]
    arm_range: dict[str, np.ndarray]
    max_joint_velocity: dict[str, np.ndarray]
    hand_qpos: dict[str, np.ndarray]
    hand_actuators: dict[str, np.ndarray]
    tcp_site: dict[str, int]
    init_arm_q: dict[str, np.ndarray]
    objects: dict[str, int] = field(default_factory=dict)
    hand_copy: np.ndarray = field(default_factory=copy_matrix)

    def to_xml(self) -> str:
        """MJCF text of the composed model."""
        return self.spec.to_xml()

    def make_data(self) -> mujoco.MjData:
        """MjData at the init pose: arms at ``init_arm_q``, hands open, ctrl = current targets, forward run."""
        data = mujoco.MjData(self.model)
        for arm in self.arms:
            data.qpos[self.arm_qpos[arm]] = self.init_arm_q[arm]
            data.ctrl[self.arm_actuators[arm]] = self.init_arm_q[arm]
            data.ctrl[self.hand_actuators[arm]] = hand_joint_targets(np.zeros(6))
        mujoco.mj_forward(self.model, data)
        return data

    def set_hand(self, data: mujoco.MjData, arm: str, command: np.ndarray) -> np.ndarray:
        """Write the 6 Inspire commands of ``arm`` into ``data.ctrl`` via the copy map; return the (12,) targets."""
        targets = hand_joint_targets(command)
        data.ctrl[self.hand_actuators[arm]] = targets
        return targets


def _ids(model: mujoco.MjModel, obj: mujoco.mjtObj, names: list[str]) -> np.ndarray:
    return np.array([mujoco.mj_name2id(model, obj, n) for n in names], dtype=np.int64)


def build_robot(name: str = "baxter_inspire", scene: str | None = None) -> RobotModel:
    """Compose and compile ``name`` ("baxter_inspire" | "ur5_inspire") with ``scene`` (None | "box_carry" | "cup_insertion")."""
    if name not in ROBOTS:
        raise ValueError(f"build_robot: name must be one of {sorted(ROBOTS)}, got {name!r}")
    if scene is not None and scene not in scenes.SCENES:
        raise ValueError(f"build_robot: scene must be None or one of {sorted(scenes.SCENES)}, got {scene!r}")
    add_arms, arm_joints, init_q, max_vel, floor_z = ROBOTS[name]
    spec = mujoco.MjSpec()
    spec.modelname = name if scene is None else f"{name}_{scene}"
    spec.compiler.degree = False
    spec.option.timestep = TIMESTEP
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = IMPRATIO
    spec.option.noslip_iterations = NOSLIP_ITERATIONS
    spec.worldbody.add_light(pos=(0.5, 0, 2.0), dir=(0, 0, -1))
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(3, 3, 0.05), pos=(0, 0, floor_z),
                            rgba=(0.8, 0.8, 0.8, 1))
    flanges = add_arms(spec)
    for arm, flange in flanges.items():
        add_inspire_hand(spec, flange, arm, prefix=f"{arm}_hand/")
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    if scene is not None:
        scenes.SCENES[scene](spec, floor_z)
    model = spec.compile()
    arms = tuple(flanges)
    arm_jids = {a: _ids(model, mujoco.mjtObj.mjOBJ_JOINT, [f"{a}_{j}" for j in arm_joints]) for a in arms}
    hand_jids = {a: _ids(model, mujoco.mjtObj.mjOBJ_JOINT, [f"{a}_hand/{j}" for j in HAND_JOINTS]) for a in arms}
    return RobotModel(
        name=name,
        scene=scene,
        spec=spec,
        model=model,
        arms=arms,
        arm_qpos={a: model.jnt_qposadr[arm_jids[a]] for a in arms},
        arm_dof={a: model.jnt_dofadr[arm_jids[a]] for a in arms},
        arm_actuators={a: _ids(model, mujoco.mjtObj.mjOBJ_ACTUATOR, [f"{a}_{j}" for j in arm_joints]) for a in arms},
        arm_range={a: model.jnt_range[arm_jids[a]].copy() for a in arms},
        max_joint_velocity={a: max_vel.copy() for a in arms},
        hand_qpos={a: model.jnt_qposadr[hand_jids[a]] for a in arms},
        hand_actuators={a: _ids(model, mujoco.mjtObj.mjOBJ_ACTUATOR, [f"{a}_hand/{j}" for j in HAND_JOINTS])
                        for a in arms},
        tcp_site={a: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{a}_hand/tcp") for a in arms},
        init_arm_q={a: init_q[a].copy() for a in arms},
        objects={o: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, o) for o in scenes.OBJECTS.get(scene, ())},
    )
