import numpy as np
import pytest

from handkit.teleop import scenarios as S
from handkit.teleop.ik import DLSIK
from handkit.teleop.robot import build_robot
from handkit.teleop.sim import initial_commands, simulate
from handkit.teleop.types import ArmCommand


def test_reference_paths_exact_points():
    r = 0.1
    assert np.allclose(S.reference_path("circle", np.array([0.0, 1.25, 2.5]), 5.0, r),
                       [[0, 0], [-r, r], [-2 * r, 0]])
    assert np.allclose(S.reference_path("square", np.array([0.0, 0.625, 1.25, 5.0]), 5.0, r),
                       [[0, 0], [0, r], [-r, r], [0, 0]])
    assert np.allclose(S.reference_path("figure8", np.array([0.0, 1.25, 2.5]), 5.0, r), [[0, 0], [r, 0], [0, 0]])
    with pytest.raises(ValueError, match="shape"):
        S.reference_path("spiral", np.zeros(1), 5.0)


def test_interpolate_keyframes_linear_and_slerp():
    quarter = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])  # 90 deg about z
    kf = [(0.0, {"right": ArmCommand(pos=np.zeros(3), quat=np.array([1.0, 0, 0, 0]), hand=np.zeros(6))}),
          (2.0, {"right": ArmCommand(pos=np.array([0.2, 0, 0]), quat=quarter, hand=np.ones(6))})]
    mid = S.interpolate_keyframes(kf, 1.0)["right"]
    assert np.allclose(mid.pos, [0.1, 0, 0]) and np.allclose(mid.hand, 0.5)
    assert np.allclose(mid.quat, [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)])
    assert np.allclose(S.interpolate_keyframes(kf, 5.0)["right"].pos, [0.2, 0, 0])
    assert len(S.keyframe_frames(kf, frame_rate=30.0)) == 61
    with pytest.raises(ValueError, match="increase"):
        S.interpolate_keyframes([kf[1], kf[0]], 1.0)


def _run(scene, make_keyframes, edit=None):
    robot = build_robot("baxter_inspire", scene)
    ik = DLSIK(robot)
    kf = make_keyframes(initial_commands(robot, ik))
    if edit is not None:
        kf = edit(kf)
    return simulate(robot, S.keyframe_frames(kf), ik=ik)


def _release_after(index):
    """Keep keyframes up to ``index``, then open the hands and pull each palm 6 cm outward within 0.5 s."""
    outward = {"left": np.array([0.0, 0.06, 0.0]), "right": np.array([0.0, -0.06, 0.0])}

    def edit(kf):
        t, last = kf[index]
        released = {a: ArmCommand(pos=c.pos + outward[a], quat=c.quat, hand=np.zeros(6)) for a, c in last.items()}
        return kf[: index + 1] + [(t + 0.5, released), (t + 3.0, released)]
    return edit


def test_box_carry_succeeds_and_fails_when_released():
    ok = S.box_carry_success(_run("box_carry", S.box_carry_keyframes))
    assert ok.success and 5.0 < ok.time_to_success < 11.0
    assert ok.details["slip_m"] < 0.01 and ok.details["tilt_deg"] < 10
    dropped = S.box_carry_success(_run("box_carry", S.box_carry_keyframes, _release_after(5)))
    assert not dropped.success and np.isnan(dropped.time_to_success)


def test_cup_insertion_succeeds_and_fails_when_released():
    ok = S.cup_insertion_success(_run("cup_insertion", S.cup_insertion_keyframes))
    assert ok.success and 7.0 < ok.time_to_success < 10.5
    assert ok.details["final_offset_m"] < 0.006 and 0.5 < ok.details["final_depth_frac"] < 1.0
    dropped = S.cup_insertion_success(_run("cup_insertion", S.cup_insertion_keyframes, _release_after(6)))
    assert not dropped.success and dropped.details["max_drift_m"] > 0.02


def test_cup_insertion_fails_when_commands_stop_after_lift():
    robot = build_robot("baxter_inspire", "cup_insertion")
    ik = DLSIK(robot)
    frames = S.keyframe_frames(S.cup_insertion_keyframes(initial_commands(robot, ik)))
    cut = frames[: int(5.4 * 30)] + [{}] * (len(frames) - int(5.4 * 30))
    log = simulate(robot, cut, ik=ik)
    result = S.cup_insertion_success(log)
    assert not result.success and result.details["final_offset_m"] > 0.1
    assert log.counts["missing_command"] == 2 * (len(frames) - int(5.4 * 30))
