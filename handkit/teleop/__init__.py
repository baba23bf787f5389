"""Teleoperation: robot models, IK, the servo / simulation loop and its log, the session that wires
them to the mapping, scenarios and scoring."""

import os

# headless rendering (ROBOT.md): set before the first mujoco import, which every robot module makes
os.environ.setdefault("MUJOCO_GL", "egl")
