"""PNG snapshots of a simulated teleop run, replayed from its log (headless: ``MUJOCO_GL=egl`` or
``osmesa`` must be set before the first mujoco import)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import cv2
import mujoco
import numpy as np

from handkit.teleop.robot import RobotModel
from handkit.teleop.simlog import SimLog

log = logging.getLogger(__name__)


def render_snapshots(robot: RobotModel, sim_log: SimLog, out_dir: Path, count: int,
                     width: int, height: int) -> list[Path]:
    """``count`` PNG frames ``frame_NN.png`` (``width`` x ``height`` px) of the robot (and objects) at
    evenly spaced logged times, replayed from the log's joint angles and object poses; returns []
    with a warning when no GL context is available."""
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
        for n, k in enumerate(np.linspace(0, len(sim_log.t) - 1, count).astype(int)):
            for a in robot.arms:
                data.qpos[robot.arm_qpos[a]] = sim_log.arms[a].arm_q_actual[k]
                data.qpos[robot.hand_qpos[a]] = sim_log.arms[a].hand_actual[k]
            for name, body in robot.objects.items():
                if model.body_jntadr[body] >= 0:
                    adr = model.jnt_qposadr[model.body_jntadr[body]]
                    obj = sim_log.objects[name]
                    data.qpos[adr: adr + 7] = np.concatenate([obj.pos[k], obj.quat[k]])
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
