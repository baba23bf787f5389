"""Pictures of a simulated teleop run, from its log: PNG snapshots of the robot (headless:
``MUJOCO_GL=egl`` or ``osmesa`` must be set before the first mujoco import, as
:mod:`handkit.teleop` does) and the commanded-vs-achieved trajectory plot."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import mujoco
import numpy as np

from handkit.plots import save_figure
from handkit.teleop.robot import RobotModel
from handkit.teleop.simlog import SimLog, as_sim_log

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


def trajectory_plot(
    log: SimLog | Mapping[str, np.ndarray], out_png: str | os.PathLike, title: str = "", force: bool = False
) -> Path:
    """Paper B Fig. 9 style: commanded (target) vs achieved (TCP) EE position per axis over time,
    and the 3D path (equal axis scales), one row per arm; positions in mm in the robot base frame.
    ``log`` a :class:`SimLog` or its file arrays. Saved through the output guard
    (:func:`handkit.plots.save_figure`, as written by ``handkit-teleop``)."""
    log = as_sim_log(log)
    arms, t = list(log.arms), log.t
    fig = plt.figure(figsize=(14.0, 3.2 * len(arms)), dpi=110)
    for r, arm in enumerate(arms):
        cmd = log.arms[arm].pos_target * 1000.0
        ach = log.arms[arm].pos_actual * 1000.0
        for k, axis in enumerate("xyz"):
            ax = fig.add_subplot(len(arms), 4, 4 * r + k + 1)
            ax.plot(t, cmd[:, k], "--", color="tab:blue", linewidth=1.2, label="commanded")
            ax.plot(t, ach[:, k], "-", color="tab:red", linewidth=1.0, label="achieved")
            ax.set_xlabel("time (s)")
            ax.set_ylabel(f"{arm} {axis} (mm)")
            ax.grid(alpha=0.3)
            if k == 0:
                ax.legend(fontsize=7, loc="best")
        ax = fig.add_subplot(len(arms), 4, 4 * r + 4, projection="3d")
        ax.plot(*cmd.T, "--", color="tab:blue", linewidth=1.2)
        ax.plot(*ach.T, "-", color="tab:red", linewidth=1.0)
        both = np.concatenate([cmd, ach])
        mid, half = (both.max(0) + both.min(0)) / 2, max(np.ptp(both, axis=0).max() / 2, 1.0)
        ax.set(
            xlim=(mid[0] - half, mid[0] + half),
            ylim=(mid[1] - half, mid[1] + half),
            zlim=(mid[2] - half, mid[2] + half),
        )
        ax.set_xlabel("x (mm)", fontsize=7)
        ax.set_ylabel("y (mm)", fontsize=7)
        ax.set_zlabel("z (mm)", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_title(f"{arm} arm path", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, Path(out_png), force=force)
