import numpy as np
import pytest

from handkit.rotations import quat_to_rotmat, rotmat_to_quat
from handkit.teleop.ik import DLSIK, dls_step, mj_mat_to_quat
from handkit.teleop.robot import build_robot
from handkit.teleop.scenarios import move_targets
from handkit.teleop.sim import initial_commands


@pytest.fixture(scope="module")
def robot():
    return build_robot("baxter_inspire")


def test_dls_step_exact_values():
    e = np.array([1.0, -2.0, 0.5, 0.0, 0.1, 0.3])
    assert np.allclose(dls_step(np.eye(6), e, 0.0), e)
    assert np.allclose(dls_step(np.eye(6), e, 0.5), e / 1.25)
    jac = np.zeros((6, 2))
    jac[0, 0], jac[1, 1] = 2.0, 1.0
    assert np.allclose(dls_step(jac, e, 0.5), [2.0 / 4.25, -2.0 / 1.25])


def test_mujoco_and_numpy_matrix_to_quaternion_agree_up_to_sign():
    """The IK's mju_mat2Quat and the simulation log's rotations.rotmat_to_quat give the same rotation,
    over all four formula branches: random rotations (mostly trace < 0), near-180° ones, and the axis flips."""
    rng = np.random.default_rng(0)
    axis = rng.normal(size=(200, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = (np.pi - 10.0 ** rng.uniform(-12, -1, 200)) / 2
    near_180 = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis], 1)
    rots = np.concatenate([quat_to_rotmat(rng.normal(size=(400, 4))), quat_to_rotmat(near_180),
                           np.diag([1.0, -1.0, -1.0])[None], np.diag([-1.0, 1.0, -1.0])[None],
                           np.diag([-1.0, -1.0, 1.0])[None], np.eye(3)[None]])
    ours = rotmat_to_quat(rots)
    theirs = np.stack([mj_mat_to_quat(r) for r in rots])
    sign = np.where((ours * theirs).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(ours, sign * theirs, rtol=0, atol=1e-15)
    assert (ours[:, 0] >= 0).all()


def test_converges_on_random_reachable_targets(robot):
    ik = DLSIK(robot)
    rng = np.random.default_rng(0)
    lo, hi = robot.arm_range["right"].T
    mid, half = (lo + hi) / 2, 0.7 * (hi - lo) / 2
    solved = 0
    for _ in range(40):
        pos, quat = ik.fk("right", mid + half * rng.uniform(-1, 1, 7))
        sol = ik.solve("right", robot.init_arm_q["right"], pos, quat, iterations=200)
        solved += sol.pos_error < 1e-4 and sol.rot_error < 1e-3
    assert solved >= 34  # ROBOT.md §3: 92-94 % cold-start success


def test_circle_residual_one_iteration_per_frame(robot):
    ik = DLSIK(robot)
    start = initial_commands(robot, ik)
    t = np.arange(150) / 30.0
    for arm in robot.arms:
        q = robot.init_arm_q[arm]
        path = move_targets(start[arm].pos, arm, "circle", t, period=5.0)
        residuals = []
        for target in path:
            sol = ik.solve(arm, q, target, start[arm].quat, max_delta=robot.max_joint_velocity[arm] / 30.0)
            assert sol.iterations <= 1 and not sol.velocity_clamped
            q = sol.q
            residuals.append(sol.pos_error)
        assert max(residuals) < 1e-4


def test_velocity_clamp_and_scratch_data(robot):
    ik = DLSIK(robot)
    data = robot.make_data()
    before = data.qpos.copy()
    q0 = robot.init_arm_q["left"]
    pos, quat = ik.fk("left", q0)
    max_delta = np.full(7, 0.01)
    sol = ik.solve("left", q0, pos + [0.0, 0.0, -0.2], quat, max_delta=max_delta, iterations=5)
    assert sol.velocity_clamped
    assert np.all(np.abs(sol.q - q0) <= max_delta + 1e-12)
    assert sol.pos_error > 0.1
    assert np.array_equal(data.qpos, before)
    with pytest.raises(ValueError, match="arm"):
        ik.solve("middle", q0, pos, quat)
    with pytest.raises(ValueError, match="shape"):
        ik.solve("left", q0, pos[:2], quat)
