"""Task scenes in the robot base frame (metres): a table with a box to carry, or two hollow cups.

Object bodies are named as in :data:`OBJECTS`; their pose is logged as ``objects/<name>/pos|quat``.
Cup body origins sit on the cup's axis at the inside of its bottom plate; the box origin is its centre.
"""

from __future__ import annotations

import mujoco
import numpy as np

from handkit.teleop.robot.inspire import GRASP_CONDIM, GRASP_FRICTION

#: Table top height, m (z of the surface the objects stand on).
TABLE_Z = -0.085
BOX_HALF = np.array([0.10, 0.10, 0.075])
BOX_MASS = 0.5
BOX_CENTER = np.array([0.62, 0.0, TABLE_Z + BOX_HALF[2]])

#: Cup A: octagonal hollow cup carried by the right hand; outer apothem, wall, height, bottom plate (m), mass (kg).
CUP_A_RADIUS, CUP_A_WALL, CUP_A_HEIGHT, CUP_A_BOTTOM, CUP_A_MASS = 0.030, 0.004, 0.12, 0.004, 0.2
#: Cup B: fixed cup; inner apothem (6 mm clearance around A), wall, inner depth, bottom plate.
CUP_B_RADIUS, CUP_B_WALL, CUP_B_DEPTH, CUP_B_BOTTOM = 0.036, 0.006, 0.05, 0.006
CUP_A_BASE = np.array([0.62, -0.30, TABLE_Z + CUP_A_BOTTOM])
CUP_B_BASE = np.array([0.62, -0.08, TABLE_Z + CUP_B_BOTTOM])

_OCTAGON = 8


def _table(spec: mujoco.MjSpec, floor_z: float) -> None:
    spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.2, 0.45, 0.025),
                            pos=(0.65, 0.0, TABLE_Z - 0.025), rgba=(0.6, 0.45, 0.3, 1),
                            friction=GRASP_FRICTION, condim=GRASP_CONDIM)
    spec.worldbody.add_geom(name="table_leg", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=(0.03, 0.03, (TABLE_Z - 0.05 - floor_z) / 2),
                            pos=(0.65, 0.0, (TABLE_Z - 0.05 + floor_z) / 2), rgba=(0.6, 0.45, 0.3, 1))


def add_cup(body: mujoco.MjsBody, radius: float, wall: float, height: float, bottom: float, rgba,
            mass: float | None = None) -> None:
    """Hollow octagonal cup from 8 box walls spanning apothems [radius - wall, radius] (m), inner depth
    ``height`` above z = 0 and a bottom plate of thickness ``bottom`` below it; ``mass`` kg (None = static)."""
    n = _OCTAGON
    half_side = radius * np.tan(np.pi / n)
    geom_mass = None if mass is None else mass / (n + 1)
    for k in range(n):
        angle = 2 * np.pi * k / n
        quat = (np.cos(angle / 2), 0, 0, np.sin(angle / 2))
        pos = ((radius - wall / 2) * np.cos(angle), (radius - wall / 2) * np.sin(angle), height / 2)
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=(wall / 2, half_side, height / 2), pos=pos,
                          quat=quat, rgba=rgba, friction=GRASP_FRICTION, condim=GRASP_CONDIM)
        if geom_mass is not None:
            g.mass = geom_mass
    g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=(radius, bottom / 2, 0), pos=(0, 0, -bottom / 2),
                      rgba=rgba, friction=GRASP_FRICTION, condim=GRASP_CONDIM)
    if geom_mass is not None:
        g.mass = geom_mass


def add_box_carry(spec: mujoco.MjSpec, floor_z: float) -> None:
    """Table + free 0.2 x 0.2 x 0.15 m, 0.5 kg box (body ``box``) centred at :data:`BOX_CENTER`."""
    _table(spec, floor_z)
    box = spec.worldbody.add_body(name="box", pos=BOX_CENTER)
    box.add_freejoint(name="box")
    box.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=BOX_HALF, mass=BOX_MASS, rgba=(0.2, 0.5, 0.8, 1),
                 friction=GRASP_FRICTION, condim=GRASP_CONDIM)


def add_cup_insertion(spec: mujoco.MjSpec, floor_z: float) -> None:
    """Table + free hollow cup A (``cup_a``, 0.2 kg) and a fixed, wider cup B (``cup_b``)."""
    _table(spec, floor_z)
    cup_a = spec.worldbody.add_body(name="cup_a", pos=CUP_A_BASE)
    cup_a.add_freejoint(name="cup_a")
    add_cup(cup_a, CUP_A_RADIUS, CUP_A_WALL, CUP_A_HEIGHT, CUP_A_BOTTOM, (0.9, 0.6, 0.1, 1), mass=CUP_A_MASS)
    cup_b = spec.worldbody.add_body(name="cup_b", pos=CUP_B_BASE)
    add_cup(cup_b, CUP_B_RADIUS + CUP_B_WALL, CUP_B_WALL, CUP_B_DEPTH, CUP_B_BOTTOM, (0.3, 0.7, 0.3, 1))


SCENES = {"box_carry": add_box_carry, "cup_insertion": add_cup_insertion}
#: Logged object bodies per scene.
OBJECTS = {"box_carry": ("box",), "cup_insertion": ("cup_a", "cup_b")}
