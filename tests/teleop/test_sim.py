import time

import numpy as np
import pytest

from handkit.teleop.ik import DLSIK
from handkit.teleop.robot import build_robot
from handkit.teleop.scenarios import move_frames
from handkit.teleop.sim import COUNT_NAMES, initial_commands, simulate
from handkit.teleop.simlog import SimLog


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
    assert log.t.shape == (n,) and np.isclose(log.t[-1], 3.0)
    assert log.frame_t.shape == (f,)
    assert list(log.arms) == ["left", "right"] and not log.objects
    for arm in log.arms.values():
        for key, width in (("pos_target", 3), ("pos_ik", 3), ("pos_actual", 3), ("quat_target", 4),
                           ("quat_ik", 4), ("quat_actual", 4), ("hand_target", 12), ("hand_actual", 12),
                           ("arm_q_target", 7), ("arm_q_actual", 7)):
            assert getattr(arm, key).shape == (n, width), key
        assert arm.frame_pos_target.shape == (f, 3)
        assert arm.frame_compute_s.shape == (f,) and arm.frame_hold.shape == (f,)
    assert set(COUNT_NAMES) == set(log.counts)
    assert log.counts["joint_velocity_clamped"] == 0


def test_circle_tracks_and_runs_faster_than_real_time(circle_run):
    log, wall = circle_run
    assert wall < log.t[-1]
    after = log.t > 1.0
    for arm in log.arms.values():
        ik_res = np.linalg.norm(arm.pos_ik - arm.pos_target, axis=1)[after]
        err = np.linalg.norm(arm.pos_actual - arm.pos_target, axis=1)[after]
        assert ik_res.max() < 1e-4
        assert 0.5e-3 < err.mean() < 8e-3  # servo lag with the fixed benchmark gains (ROBOT.md §5: ~3 mm)
    # mirrored arms: lateral offsets opposite, heights equal
    left, right = log.arms["left"].pos_target, log.arms["right"].pos_target
    assert np.allclose(left[:, 1] - left[0, 1], -(right[:, 1] - right[0, 1]))
    assert np.allclose(left[:, 2], right[:, 2])


def test_ur5_single_arm_circle():
    robot = build_robot("ur5_inspire")
    start = initial_commands(robot, DLSIK(robot))
    log = simulate(robot, move_frames(start, "square", period=5.0, duration=2.0))
    assert list(log.arms) == ["right"]
    assert log.arms["right"].arm_q_actual.shape == (1000, 6)
    err = np.linalg.norm(log.arms["right"].pos_actual - log.arms["right"].pos_target, axis=1)[log.t > 1.0]
    assert err.max() < 0.01


def test_missing_commands_hold_previous_target(robot, tmp_path):
    start = initial_commands(robot, DLSIK(robot))
    moved = {a: type(c)(pos=c.pos + [0.0, 0.0, 0.03], quat=c.quat, hand=np.full(6, 0.3)) for a, c in start.items()}
    held = type(moved["left"])(pos=moved["left"].pos, quat=moved["left"].quat, hand=moved["left"].hand, hold=True)
    frames = [moved] + [{}] * 14 + [{"right": None, "left": held}] * 15
    log = simulate(robot, frames)
    assert log.counts["missing_command"] == 2 * 14 + 15
    assert log.counts["hold_command"] == 15
    for a in robot.arms:
        arm = log.arms[a]
        assert np.allclose(arm.pos_target, moved[a].pos)
        assert np.allclose(arm.hand_target[-1, 4:], 0.3)
        assert abs(arm.pos_actual[-1, 2] - moved[a].pos[2]) < 0.01
        assert arm.frame_hold.tolist() == [0.0] + [1.0] * 29  # no command, then hold commands
    with pytest.raises(ValueError, match="unknown arms"):
        simulate(robot, [{"middle": moved["left"]}])
    with pytest.raises(ValueError, match="empty"):
        simulate(robot, [])


def test_log_file_keeps_its_keys_and_round_trips(robot, circle_run, tmp_path):
    log, _ = circle_run
    log = log.with_counts({"mapping_hand_missing": 3})
    path = log.save(tmp_path / "run" / "log.npz")
    with np.load(path) as f:
        keys, dtypes = f.files, {k: f[k].dtype for k in f.files}
    step = ("pos_target", "pos_ik", "pos_actual", "quat_target", "quat_ik", "quat_actual", "hand_target",
            "hand_actual", "arm_q_target", "arm_q_actual")
    frame = ("frame_pos_target", "frame_compute_s", "frame_hold")
    assert keys == (["t"] + [f"{a}/{k}" for a in ("left", "right") for k in step] + ["frame_t"]
                    + [f"{a}/{k}" for a in ("left", "right") for k in frame]
                    + [f"counts/{c}" for c in (*COUNT_NAMES, "mapping_hand_missing")])
    assert all(d == np.int64 if k.startswith("counts/") else d == np.float64 for k, d in dtypes.items())
    again = SimLog.load(path)
    assert list(again.arms) == list(log.arms) and again.counts == log.counts
    for a, arm in log.arms.items():
        for field in step + frame:
            np.testing.assert_array_equal(getattr(again.arms[a], field), getattr(arm, field))
    np.testing.assert_array_equal(again.t, log.t)
    arrays = log.to_arrays()
    with pytest.raises(ValueError, match="unknown key 'extra'"):
        SimLog.from_arrays(arrays | {"extra": np.zeros(1)})
    with pytest.raises(KeyError, match="missing key 'left/quat_ik'"):
        SimLog.from_arrays({k: v for k, v in arrays.items() if k != "left/quat_ik"})
    with pytest.raises(ValueError, match=r"'right/pos_actual' contains non-finite"):
        SimLog.from_arrays(arrays | {"right/pos_actual": np.full_like(arrays["right/pos_actual"], np.nan)})
