"""UR5-like 6-DoF arm from primitive geoms (paper B's single-arm setup).

Link offsets are the UR5 kinematics (DH d1 = 0.089159, a2 = -0.425, a3 = -0.39225,
d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m, with the 0.13585 / -0.1197 shoulder / elbow
offsets); masses are the published link masses, joint ranges +-2 pi (elbow +-pi).
The arm stands on a pedestal whose top is the robot base frame origin.
"""

from __future__ import annotations

import mujoco
import numpy as np

from handkit.teleop.robot.baxter import add_arm_servo, add_visual_link

ARM_JOINTS: tuple[str, ...] = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
ARM_KP = np.array([2000.0, 2000.0, 1000.0, 300.0, 300.0, 300.0])
#: UR5 joint torque limits, N m.
ARM_TORQUE = np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])
#: UR5 joint speed limit, rad/s (180 deg/s).
ARM_MAX_VELOCITY = np.full(6, np.pi)
INIT_QPOS = {"right": np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])}
FLOOR_Z = -0.8

_R90Y = (0.7071068, 0, 0.7071068, 0)
# (link, pos, quat, axis, mass, com, inertia (diag), range, collision (radius, half))
_LINKS = (
    ("shoulder", (0, 0, 0.089159), (1, 0, 0, 0), (0, 0, 1), 3.7, (0, 0, 0), (0.0102675, 0.0102675, 0.00666),
     (-2 * np.pi, 2 * np.pi), (0.06, 0.06)),
    ("upper_arm", (0, 0.13585, 0), _R90Y, (0, 1, 0), 8.393, (0, 0, 0.2125), (0.133886, 0.133886, 0.0151074),
     (-2 * np.pi, 2 * np.pi), (0.054, 0.06)),
    ("forearm", (0, -0.1197, 0.425), (1, 0, 0, 0), (0, 1, 0), 2.275, (0, 0, 0.196), (0.0311796, 0.0311796, 0.004095),
     (-np.pi, np.pi), (0.04, 0.05)),
    ("wrist_1", (0, 0, 0.39225), _R90Y, (0, 1, 0), 1.219, (0, 0.093, 0), (0.0025599, 0.0025599, 0.0021942),
     (-2 * np.pi, 2 * np.pi), (0.04, 0.045)),
    ("wrist_2", (0, 0.093, 0), (1, 0, 0, 0), (0, 0, 1), 1.219, (0, 0, 0.09465), (0.0025599, 0.0025599, 0.0021942),
     (-2 * np.pi, 2 * np.pi), (0.04, 0.045)),
    ("wrist_3", (0, 0, 0.09465), (1, 0, 0, 0), (0, 1, 0), 0.1879, (0, 0.0771, 0), (9.89e-05, 9.89e-05, 1.32e-04),
     (-2 * np.pi, 2 * np.pi), (0.04, 0.03)),
)
_FLANGE_POS = (0, 0.0823, 0)
#: Flange frame with z along the wrist_3 axis (+y), out of the tool plate.
_FLANGE_QUAT = (0.7071068, -0.7071068, 0, 0)
_RGBA = (0.6, 0.65, 0.7, 1)


def add_ur5(spec: mujoco.MjSpec) -> dict[str, mujoco.MjsBody]:
    """Add the UR5-like arm (one arm named ``"right"``) on a pedestal; return ``{"right": flange body}``."""
    world = spec.worldbody
    world.add_geom(name="ur5_pedestal", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=(0.08, -FLOOR_Z / 2 - 0.005, 0),
                   pos=(0, 0, FLOOR_Z / 2 - 0.005), rgba=(0.2, 0.2, 0.2, 1))
    parent = world.add_body(name="right_base")
    parent.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=(0.075, 0.04, 0), pos=(0, 0, 0.04), mass=4.0,
                    rgba=_RGBA, contype=0, conaffinity=0, group=1)
    for i, (link, pos, quat, axis, mass, com, inertia, jrange, (radius, half)) in enumerate(_LINKS):
        body = parent.add_body(name=f"right_{link}", pos=pos, quat=quat)
        body.explicitinertial = True
        body.ipos, body.mass, body.inertia = com, mass, inertia
        joint = f"right_{ARM_JOINTS[i]}"
        body.add_joint(name=joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis, range=jrange, armature=0.01)
        body.add_geom(name=f"{joint}_collision", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=(radius, half, 0),
                      quat=(0.7071068, -0.7071068, 0, 0) if axis == (0, 1, 0) else (1, 0, 0, 0), mass=0, rgba=_RGBA)
        child = _LINKS[i + 1][1] if i + 1 < len(_LINKS) else _FLANGE_POS
        add_visual_link(body, child, 0.035, _RGBA)
        add_arm_servo(spec, joint, ARM_KP[i], ARM_TORQUE[i], jrange)
        parent = body
    return {"right": parent.add_body(name="right_flange", pos=_FLANGE_POS, quat=_FLANGE_QUAT)}
