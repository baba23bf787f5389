import time

import mujoco
import numpy as np
import pytest

from handkit.teleop.robot import HAND_JOINTS, build_robot, copy_matrix, hand_joint_targets
from handkit.teleop.types import INSPIRE_COMMANDS


@pytest.fixture(scope="module")
def baxter():
    return build_robot("baxter_inspire")


def test_compiles_fast_with_expected_structure(baxter):
    start = time.perf_counter()
    robot = build_robot("baxter_inspire")
    assert time.perf_counter() - start < 1.0
    m = robot.model
    assert (m.nq, m.nv, m.nu, m.njnt) == (38, 38, 38, 38)
    assert robot.arms == ("left", "right")
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    assert names[:7] == ["left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2"]
    assert names[7:19] == [f"left_hand/{j}" for j in HAND_JOINTS]
    assert m.opt.timestep == 0.002 and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.impratio == 10
    assert np.allclose(m.actuator_gainprm[robot.arm_actuators["right"], 0], [800, 800, 400, 400, 150, 150, 150])
    assert np.allclose(m.actuator_forcerange[robot.arm_actuators["right"], 1], [50, 100, 50, 50, 15, 15, 15])
    assert np.allclose(m.jnt_range[m.actuator_trnid[robot.arm_actuators["right"], 0]][1], [-2.147, 1.047])
    ur5 = build_robot("ur5_inspire")
    assert (ur5.model.nq, ur5.model.nu, ur5.arms) == (18, 18, ("right",))
    again = mujoco.MjModel.from_xml_string(robot.to_xml())
    assert again.nq == 38


@pytest.mark.parametrize("name", ["baxter_inspire", "ur5_inspire"])
def test_no_contacts_at_init_pose(name):
    robot = build_robot(name)
    assert robot.make_data().ncon == 0


def test_copy_map_is_the_published_coupling():
    m = copy_matrix()
    assert m.shape == (12, 6) and np.all(m.sum(axis=1) == 1)
    assert m[:, INSPIRE_COMMANDS.index("thumb_bend")].tolist() == [0, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0]
    assert m[:, INSPIRE_COMMANDS.index("little")].tolist() == [0] * 10 + [1, 1]
    targets = hand_joint_targets(np.array([2.0, 2.0, 0.5, 0.0, 0.0, 1.9]))
    assert np.allclose(targets, [1.30, 0.68, 0.68, 0.77, 0.5, 0.5, 0, 0, 0, 0, 1.62, 1.87])
    with pytest.raises(ValueError, match="hand command"):
        hand_joint_targets(np.zeros(5))


@pytest.mark.parametrize("command", range(6))
def test_each_finger_command_moves_only_its_joints(baxter, command):
    data = baxter.make_data()
    cmd = np.zeros(6)
    cmd[command] = 0.6
    driven = copy_matrix()[:, command] > 0
    for arm in baxter.arms:
        baxter.set_hand(data, arm, cmd)
    for _ in range(150):
        mujoco.mj_step(baxter.model, data)
    for arm in baxter.arms:
        q = data.qpos[baxter.hand_qpos[arm]]
        assert np.all(np.abs(q[driven] - 0.6) < 0.03), (arm, q)
        assert np.all(np.abs(q[~driven]) < 0.01), (arm, q)


def test_gravity_compensation_holds_init_pose(baxter):
    data = baxter.make_data()
    start = {a: data.site_xpos[baxter.tcp_site[a]].copy() for a in baxter.arms}
    for _ in range(500):
        mujoco.mj_step(baxter.model, data)
    for arm in baxter.arms:
        assert np.linalg.norm(data.site_xpos[baxter.tcp_site[arm]] - start[arm]) < 0.003


def test_bad_names_raise():
    with pytest.raises(ValueError, match="name"):
        build_robot("panda")
    with pytest.raises(ValueError, match="scene"):
        build_robot("baxter_inspire", scene="kitchen")


def _ur5_dh_flange(q):
    """UR5 forward kinematics from its published DH table (base rotated 180° about z, as in the model)."""
    a, alpha = [0, -0.425, -0.39225, 0, 0, 0], [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]
    d = [0.089159, 0, 0, 0.10915, 0.09465, 0.0823]
    t = np.diag([-1.0, -1.0, 1.0, 1.0])
    for i in range(6):
        ct, st, ca, sa = np.cos(q[i]), np.sin(q[i]), np.cos(alpha[i]), np.sin(alpha[i])
        t = t @ np.array([[ct, -st * ca, st * sa, a[i] * ct], [st, ct * ca, -ct * sa, a[i] * st],
                          [0, sa, ca, d[i]], [0, 0, 0, 1]])
    return t[:3, 3]


def test_ur5_matches_dh_kinematics():
    robot = build_robot("ur5_inspire")
    data = mujoco.MjData(robot.model)
    flange = mujoco.mj_name2id(robot.model, mujoco.mjtObj.mjOBJ_BODY, "right_flange")
    for q in np.random.default_rng(0).uniform(-2, 2, (5, 6)):
        data.qpos[robot.arm_qpos["right"]] = q
        mujoco.mj_kinematics(robot.model, data)
        assert np.allclose(data.xpos[flange], _ur5_dh_flange(q), atol=1e-5)
