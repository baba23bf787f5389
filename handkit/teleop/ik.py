"""Damped-least-squares inverse kinematics of one arm's palm TCP (ROBOT.md §3).

Works on its own scratch ``MjData``, so it never disturbs a running simulation. Positions in
metres (robot base frame), quaternions wxyz, joint angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from handkit.teleop.robot.model import RobotModel


@dataclass(frozen=True)
class IKSolution:
    """One IK solve: joint angles q (n_arm,), their TCP pose pos (3,) / quat (4,), the remaining
    position error (m) and rotation error (rad), the iterations used and which safety clamps fired."""

    q: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    pos_error: float
    rot_error: float
    iterations: int
    step_capped: bool
    limit_clamped: bool
    velocity_clamped: bool


def mj_mat_to_quat(matrix: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) or (9,) -> unit quaternion (4,) wxyz by MuJoCo's ``mju_mat2Quat`` (w may be < 0).

    The IK's conversion, kept instead of :func:`handkit.rotations.rotmat_to_quat` (the same rotation
    within 1e-15, with w >= 0): it is two orders of magnitude faster on one matrix, and the grasp
    targets of :mod:`handkit.teleop.scenarios` are converted with it too, because their contact runs
    turn a one-ulp change of a target into millimetres.
    """
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(matrix, dtype=np.float64).ravel())
    return quat


def dls_step(jac: np.ndarray, error: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e for J (6, n), e (6,) -> dq (n,) (ROBOT.md §3)."""
    jjt = jac @ jac.T
    jjt[np.diag_indices_from(jjt)] += damping * damping
    return jac.T @ np.linalg.solve(jjt, error)


class DLSIK:
    """DLS IK on the arm joints of a :class:`RobotModel`, warm-started from the caller's ``q_start``.

    ``damping`` λ; ``max_step`` cap on |dq| per iteration (rad); ``iterations`` per :meth:`solve`
    (1 = one step per teleop frame); ``pos_tol`` (m) / ``rot_tol`` (rad) stop early.
    """

    def __init__(self, robot: RobotModel, damping: float = 0.01, max_step: float = 0.5, iterations: int = 1,
                 pos_tol: float = 1e-4, rot_tol: float = 1e-3):
        self.robot = robot
        self.damping = damping
        self.max_step = max_step
        self.iterations = iterations
        self.pos_tol = pos_tol
        self.rot_tol = rot_tol
        self.data = robot.make_data()
        self._jacp = np.zeros((3, robot.model.nv))
        self._jacr = np.zeros((3, robot.model.nv))
        self._rot = np.zeros(3)

    def _forward(self, arm: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Set the scratch arm to q, run kinematics; return TCP pos (3,), quat (4,), rotation matrix (3, 3)."""
        model, data = self.robot.model, self.data
        data.qpos[self.robot.arm_qpos[arm]] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        site = self.robot.tcp_site[arm]
        xmat = data.site_xmat[site]
        return data.site_xpos[site].copy(), mj_mat_to_quat(xmat), xmat.reshape(3, 3).copy()

    def error(self, pos: np.ndarray, quat: np.ndarray, target_pos: np.ndarray, target_quat: np.ndarray,
              rot: np.ndarray) -> np.ndarray:
        """6-D world-frame pose error [p* − p, R · subQuat(q*, q)] (subQuat is in the current site frame)."""
        mujoco.mju_subQuat(self._rot, target_quat, quat)
        return np.concatenate([target_pos - pos, rot @ self._rot])

    def fk(self, arm: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP pos (3,) m and quat (4,) wxyz of ``arm`` at joint angles q."""
        pos, quat, _ = self._forward(arm, np.asarray(q, dtype=np.float64))
        return pos, quat

    def solve(self, arm: str, q_start: np.ndarray, target_pos: np.ndarray, target_quat: np.ndarray,
              max_delta: np.ndarray | None = None, iterations: int | None = None) -> IKSolution:
        """Solve for ``arm`` from ``q_start``; ``max_delta`` (n_arm,) rad bounds |q − q_start| (velocity clamp)."""
        if arm not in self.robot.arms:
            raise ValueError(f"DLSIK.solve: arm must be one of {self.robot.arms}, got {arm!r}")
        target_pos = np.asarray(target_pos, dtype=np.float64)
        target_quat = np.asarray(target_quat, dtype=np.float64)
        if target_pos.shape != (3,) or target_quat.shape != (4,):
            raise ValueError(f"DLSIK.solve: target pos/quat must have shapes (3,)/(4,), got "
                             f"{target_pos.shape}/{target_quat.shape}")
        target_quat = target_quat / np.linalg.norm(target_quat)
        model, data = self.robot.model, self.data
        dofs, site = self.robot.arm_dof[arm], self.robot.tcp_site[arm]
        lo, hi = self.robot.arm_range[arm].T
        q_start = np.asarray(q_start, dtype=np.float64)
        q = q_start.copy()
        step_capped = limit_clamped = velocity_clamped = False
        pos, quat, rot = self._forward(arm, q)
        err = self.error(pos, quat, target_pos, target_quat, rot)
        used, budget = 0, iterations or self.iterations
        while used < budget and not (np.linalg.norm(err[:3]) < self.pos_tol and np.linalg.norm(err[3:]) < self.rot_tol):
            used += 1
            mujoco.mj_jacSite(model, data, self._jacp, self._jacr, site)
            jac = np.vstack([self._jacp[:, dofs], self._jacr[:, dofs]])
            dq = dls_step(jac, err, self.damping)
            peak = np.abs(dq).max()
            if peak > self.max_step:
                dq *= self.max_step / peak
                step_capped = True
            q_new = q + dq
            if max_delta is not None:
                q_lim = np.clip(q_new, q_start - max_delta, q_start + max_delta)
                velocity_clamped |= bool(np.any(q_lim != q_new))
                q_new = q_lim
            q_lim = np.clip(q_new, lo, hi)
            limit_clamped |= bool(np.any(q_lim != q_new))
            q = q_lim
            pos, quat, rot = self._forward(arm, q)
            err = self.error(pos, quat, target_pos, target_quat, rot)
        return IKSolution(q=q, pos=pos, quat=quat, pos_error=float(np.linalg.norm(err[:3])),
                          rot_error=float(np.linalg.norm(err[3:])), iterations=used, step_capped=step_capped,
                          limit_clamped=limit_clamped, velocity_clamped=velocity_clamped)
