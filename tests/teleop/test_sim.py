import time

import numpy as np
import pytest

from handkit.teleop.ik import DLSIK
from handkit.teleop.robot import build_robot
from handkit.teleop.scenarios import move_frames
from handkit.teleop.sim import COUNT_NAMES, initial_commands, load_log, save_log, simulate


@pytest.fixture(scope="module")
def robot():
    return build_robot("baxter_inspire")


@pytest.fixture(scope="module")
def circle_run(robot):
    start = initial_commands(robot, DLSIK(robot))
    frames = move_frames(start, "circle", period=5.0, duration=3.0)
    tic = time.perf_counter()
    log = simulate(robot, frames)
    return log, time.perf_counter() - tic


def test_log_follows_the_contract(robot, circle_run):
    log, _ = circle_run
    n, f = 1500, 90  # 3 s at dt 2 ms; 3 s at 30 Hz
    assert log["t"].shape == (n,) and np.isclose(log["t"][-1], 3.0)
    assert log["frame_t"].shape == (f,)
    for arm in ("left", "right"):
        for key, width in (("pos_target", 3), ("pos_ik", 3), ("pos_actual", 3), ("quat_target", 4),
                           ("quat_ik", 4), ("quat_actual", 4), ("hand_target", 12), ("hand_actual", 12),
                           ("arm_q_target", 7), ("arm_q_actual", 7)):
            assert log[f"{arm}/{key}"].shape == (n, width), key
        assert log[f"{arm}/frame_pos_target"].shape == (f, 3)
        assert log[f"{arm}/frame_compute_s"].shape == (f,)
    assert {f"counts/{c}" for c in COUNT_NAMES} <= set(log)
    assert int(log["counts/joint_velocity_clamped"]) == 0


def test_circle_tracks_and_runs_faster_than_real_time(circle_run):
    log, wall = circle_run
    assert wall < log["t"][-1]
    after = log["t"] > 1.0
    for arm in ("left", "right"):
        ik_res = np.linalg.norm(log[f"{arm}/pos_ik"] - log[f"{arm}/pos_target"], axis=1)[after]
        err = np.linalg.norm(log[f"{arm}/pos_actual"] - log[f"{arm}/pos_target"], axis=1)[after]
        assert ik_res.max() < 1e-4
        assert 0.5e-3 < err.mean() < 8e-3  # servo lag with the fixed benchmark gains (ROBOT.md §5: ~3 mm)
    # mirrored arms: lateral offsets opposite, heights equal
    assert np.allclose(log["left/pos_target"][:, 1] - log["left/pos_target"][0, 1],
                       -(log["right/pos_target"][:, 1] - log["right/pos_target"][0, 1]))
    assert np.allclose(log["left/pos_target"][:, 2], log["right/pos_target"][:, 2])


def test_ur5_single_arm_circle():
    robot = build_robot("ur5_inspire")
    start = initial_commands(robot, DLSIK(robot))
    log = simulate(robot, move_frames(start, "square", period=5.0, duration=2.0))
    assert not any(k.startswith("left/") for k in log)
    assert log["right/arm_q_actual"].shape == (1000, 6)
    err = np.linalg.norm(log["right/pos_actual"] - log["right/pos_target"], axis=1)[log["t"] > 1.0]
    assert err.max() < 0.01


def test_missing_commands_hold_previous_target(robot, tmp_path):
    start = initial_commands(robot, DLSIK(robot))
    moved = {a: type(c)(pos=c.pos + [0.0, 0.0, 0.03], quat=c.quat, hand=np.full(6, 0.3)) for a, c in start.items()}
    held = type(moved["left"])(pos=moved["left"].pos, quat=moved["left"].quat, hand=moved["left"].hand, hold=True)
    frames = [moved] + [{}] * 14 + [{"right": None, "left": held}] * 15
    log = simulate(robot, frames)
    assert int(log["counts/missing_command"]) == 2 * 14 + 15
    assert int(log["counts/hold_command"]) == 15
    for arm in robot.arms:
        assert np.allclose(log[f"{arm}/pos_target"], moved[arm].pos)
        assert np.allclose(log[f"{arm}/hand_target"][-1, 4:], 0.3)
        assert abs(log[f"{arm}/pos_actual"][-1, 2] - moved[arm].pos[2]) < 0.01
    path = save_log(log, tmp_path / "run.npz")
    again = load_log(path)
    assert set(again) == set(log) and np.array_equal(again["right/pos_actual"], log["right/pos_actual"])
    with pytest.raises(ValueError, match="unknown arms"):
        simulate(robot, [{"middle": moved["left"]}])
    with pytest.raises(ValueError, match="empty"):
        simulate(robot, [])
