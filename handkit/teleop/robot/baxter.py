"""Rethink Baxter: torso, pedestal and two 7-DoF arms from primitive geoms.

Joint tree, axes, ranges, inertials and collision cylinders follow the published Baxter MJCF
(robosuite ``robots/baxter/robot.xml``). The robot base frame is the MuJoCo world frame
(x forward, y left, z up, metres); the floor is at z = :data:`FLOOR_Z`.
"""

from __future__ import annotations

import mujoco
import numpy as np

ARM_JOINTS: tuple[str, ...] = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")
#: Position-servo stiffness per arm joint, N m / rad (ROBOT.md §5); kv = sqrt(kp).
ARM_KP = np.array([800.0, 800.0, 400.0, 400.0, 150.0, 150.0, 150.0])
#: Baxter joint torque limits, N m (servo force range).
ARM_TORQUE = np.array([50.0, 100.0, 50.0, 50.0, 15.0, 15.0, 15.0])
#: Baxter joint velocity limits, rad/s (the IK's per-frame velocity clamp).
ARM_MAX_VELOCITY = np.array([1.5, 1.5, 1.5, 1.5, 4.0, 4.0, 4.0])
#: Initial arm joint angles per side (robosuite ``init_qpos``, ROBOT.md §1 step 6), rad.
INIT_QPOS = {
    "left": np.array([-0.403, -0.636, -0.114, 1.432, -0.735, 1.205, 0.269]),
    "right": np.array([0.403, -0.636, 0.114, 1.432, 0.735, 1.205, -0.269]),
}
FLOOR_Z = -0.96

# (link, pos, quat, inertial pos, inertial quat, mass, diaginertia, joint range, collision (radius, half, z)).
_LINKS = (
    ("upper_shoulder", (0.055695, 0, 0.011038), (1, 0, 0, 0), (0.01783, 0.00086, 0.19127),
     (0.975667, 0.0673303, -0.206117, 0.0325173), 5.70044, (0.0498344, 0.0377511, 0.0331351),
     (-1.70168, 1.70168), (0.06, 0.1361, 0.1361)),
    ("lower_shoulder", (0.069, 0, 0.27035), (0.707107, -0.707107, 0, 0), (0.06845, 0.00269, -0.00529),
     (0.447487, 0.536948, 0.56425, 0.439391), 3.22698, (0.0278991, 0.0212327, 0.0112937),
     (-2.147, 1.047), (0.06, 0.06, 0.0)),
    ("upper_elbow", (0.102, 0, 0), (0.5, 0.5, 0.5, 0.5), (-0.00276, 0.00132, 0.18086),
     (0.838995, -0.0423128, -0.121287, 0.52876), 4.31272, (0.0287695, 0.0273625, 0.011409),
     (-3.05418, 3.05418), (0.06, 0.0535, -0.0535)),
    ("lower_elbow", (0.069, 0, 0.26242), (0.5, -0.5, -0.5, -0.5), (0.02611, 0.00159, -0.01117),
     (0.440433, 0.577149, 0.562777, 0.395221), 2.07206, (0.0132096, 0.00950002, 0.00685697),
     (-0.05, 2.618), (0.06, 0.05, 0.0)),
    ("upper_forearm", (0.10359, 0, 0), (0.5, 0.5, 0.5, 0.5), (-0.00168, 0.0046, 0.13952),
     (0.892709, -0.0256256, 0.00446984, 0.449882), 2.24665, (0.016916, 0.0165511, 0.00371123),
     (-3.059, 3.059), (0.06, 0.044, -0.044)),
    ("lower_forearm", (0.01, 0, 0.2707), (0.5, -0.5, -0.5, -0.5), (0.06041, 0.00697, 0.006),
     (0.456911, 0.468526, 0.475683, 0.587743), 1.60979, (0.00708828, 0.00552689, 0.00379383),
     (-1.5708, 2.094), (0.06, 0.05, 0.0)),
    ("wrist", (0.115975, 0, 0), (0.5, 0.5, 0.5, 0.5), (0.00198, 0.00125, 0.01855),
     (0.0594843, 0.68926, -0.16016, 0.704082), 0.35093, (0.0003082, 0.000269928, 0.000251035),
     (-3.059, 3.059), (0.06, 0.0825, 0.0)),
)
#: Flange (hand mount) offset in the wrist link frame.
_FLANGE_POS = (0, 0, 0.11355)
_MOUNT = {
    "right": ((0.024645, -0.219645, 0.118588), (0.923879, 0, 0, -0.382684)),
    "left": ((0.024645, 0.219645, 0.118588), (0.923879, 0, 0, 0.382684)),
}
_ARM_RGBA = (0.5, 0.1, 0.1, 1)


def add_visual_link(body: mujoco.MjsBody, end, radius: float, rgba) -> None:
    """Massless, non-colliding capsule from the body origin to ``end`` (body frame, m)."""
    if np.linalg.norm(end) < 1e-6:
        return
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=(0, 0, 0, *end), size=(radius, 0, 0),
                  contype=0, conaffinity=0, group=1, mass=0, rgba=rgba)


def add_arm_servo(spec: mujoco.MjSpec, joint: str, kp: float, force: float, joint_range) -> None:
    """Position servo on ``joint``: kp, kv = sqrt(kp), ctrl range = joint range, force limit +-force."""
    act = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=kp, kv=float(np.sqrt(kp)))
    act.ctrlrange = joint_range
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = (-force, force)
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _add_arm(spec: mujoco.MjSpec, torso: mujoco.MjsBody, side: str) -> mujoco.MjsBody:
    pos, quat = _MOUNT[side]
    parent = torso.add_body(name=f"{side}_arm_mount", pos=pos, quat=quat)
    for i, (link, lpos, lquat, ipos, iquat, mass, inertia, jrange, (radius, half, cz)) in enumerate(_LINKS):
        body = parent.add_body(name=f"{side}_{link}", pos=lpos, quat=lquat)
        body.explicitinertial = True
        body.ipos, body.iquat, body.mass, body.inertia = ipos, iquat, mass, inertia
        joint = f"{side}_{ARM_JOINTS[i]}"
        body.add_joint(name=joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=(0, 0, 1), range=jrange, armature=0.01)
        body.add_geom(name=f"{joint}_collision", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=(radius, half, 0),
                      pos=(0, 0, cz), mass=0, rgba=_ARM_RGBA)
        child = _LINKS[i + 1][1] if i + 1 < len(_LINKS) else _FLANGE_POS
        add_visual_link(body, child, 0.045, _ARM_RGBA)
        add_arm_servo(spec, joint, ARM_KP[i], ARM_TORQUE[i], jrange)
        parent = body
    return parent.add_body(name=f"{side}_flange", pos=_FLANGE_POS)


def add_baxter(spec: mujoco.MjSpec) -> dict[str, mujoco.MjsBody]:
    """Add Baxter (base, torso, pedestal, head collision spheres, two arms); return the flange body per arm.

    Each flange body has z pointing out of the wrist; hands attach there.
    """
    world = spec.worldbody
    base = world.add_body(name="base", mass=10.0, inertia=(1e-3, 1e-3, 1e-3))
    base.explicitinertial = True
    torso = base.add_body(name="torso")
    torso.explicitinertial = True
    torso.mass, torso.inertia = 35.3365, (1.87139, 1.66268, 0.779991)
    torso.add_geom(name="pedestal_base", type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.46, 0.425, 0.16),
                   pos=(-0.04, 0, -0.8), mass=0, rgba=(0.2, 0.2, 0.2, 1))
    torso.add_geom(name="pedestal_column", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=(0.165, 0.25, 0),
                   pos=(0, 0, -0.35), mass=0, rgba=(0.2, 0.2, 0.2, 1))
    torso.add_geom(name="torso", type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.12, 0.14, 0.2), pos=(-0.06, 0, 0.25),
                   mass=0, rgba=(0.5, 0.1, 0.1, 1), contype=0, conaffinity=0, group=1)
    for k, y in enumerate((-0.04, 0.04)):
        torso.add_geom(name=f"head_collision_{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=(0.22, 0, 0),
                       pos=(0.04, y, 0.75), mass=0, rgba=(0.8, 0.3, 0.3, 0.3))
    flanges = {side: _add_arm(spec, torso, side) for side in ("left", "right")}
    for side in ("left", "right"):
        spec.add_exclude(bodyname1=f"{side}_upper_shoulder", bodyname2="torso")
        spec.add_exclude(bodyname1=f"{side}_upper_shoulder", bodyname2=f"{side}_upper_elbow")
        spec.add_exclude(bodyname1=f"{side}_lower_shoulder", bodyname2="torso")
    return flanges
