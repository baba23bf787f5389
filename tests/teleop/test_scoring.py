"""Teleop scores on synthetic simulation logs with known answers (handkit.teleop.scoring)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from handkit.teleop import scoring
from handkit.teleop.simlog import SimLog

DT = 0.002  # physics step, s
FRAME_DT = 1.0 / 30.0
RADIUS, PERIOD = 0.1, 2.0  # circle r = 10 cm, T = 2 s: 0.314 m/s


def circle(t: np.ndarray) -> np.ndarray:
    """(N, 3) m: circle of RADIUS in the x-z plane around (0.6, 0, 0.3)."""
    w = 2 * np.pi / PERIOD
    return np.stack([0.6 + RADIUS * np.cos(w * t), np.zeros_like(t), 0.3 + RADIUS * np.sin(w * t)], axis=-1)


def make_log(duration: float = 3.0, delay: float = 0.0, arms=("left", "right")) -> dict[str, np.ndarray]:
    """The file arrays of a log where every arm tracks the circle exactly, ``delay`` s late."""
    t = np.arange(round(duration / DT)) * DT
    frame_t = np.arange(math.ceil(duration / FRAME_DT)) * FRAME_DT
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1))
    log = {
        "t": t,
        "frame_t": frame_t,
        "counts/joint_velocity_clamped": np.array(3),
        "counts/workspace_clamped": np.array(1),
    }
    for a in arms:
        log |= {
            f"{a}/pos_target": circle(t),
            f"{a}/pos_ik": circle(t),
            f"{a}/pos_actual": circle(t - delay),
            f"{a}/quat_target": quat,
            f"{a}/quat_ik": quat,
            f"{a}/quat_actual": quat.copy(),
            f"{a}/hand_target": np.full((t.size, 12), 0.5),
            f"{a}/hand_actual": np.full((t.size, 12), 0.5),
            f"{a}/arm_q_target": np.zeros((t.size, 7)),
            f"{a}/arm_q_actual": np.zeros((t.size, 7)),
            f"{a}/frame_pos_target": circle(frame_t),
            f"{a}/frame_compute_s": np.full(frame_t.size, 2e-4),
        }
    return log


@pytest.mark.parametrize("delay", [0.0, 0.100, 0.037])
def test_latency_recovers_known_delay(delay):
    log = make_log(delay=delay)
    lat = scoring.latency(SimLog.from_arrays(log), "right")
    assert abs(lat["latency_ms"] - delay * 1000) <= 2.0
    # 37 ms lies between grid points: the best grid point is 1 ms off, 0.314 m/s * 1 ms = 0.31 mm residual
    assert lat["latency_residual_mm"] == pytest.approx(0.0 if delay != 0.037 else 0.314, abs=0.02)
    # without the shift the error is the chord of the delay: 2 r sin(pi delay / T)
    track = scoring.tracking_error(SimLog.from_arrays(log), "right")
    assert track["track_mean_mm"] == pytest.approx(
        2000 * RADIUS * math.sin(math.pi * delay / PERIOD), rel=1e-6, abs=1e-9
    )


def test_constant_offset_gives_equal_mean_rms_max_and_warmup_is_excluded():
    log = make_log()
    log["right/pos_actual"] = log["right/pos_target"] + [0.003, 0.004, 0.0]  # 5 mm
    log["right/pos_actual"][: round(0.5 / DT)] += 1.0  # a 1 m error inside the 1 s warm-up
    e = scoring.tracking_error(SimLog.from_arrays(log), "right")
    assert e["track_mean_mm"] == pytest.approx(5.0, abs=1e-9)
    assert e["track_rms_mm"] == pytest.approx(5.0, abs=1e-9)
    assert e["track_max_mm"] == pytest.approx(5.0, abs=1e-9)
    assert scoring.tracking_error(SimLog.from_arrays(log), "right", warmup_s=0.0)["track_max_mm"] > 900


def test_ik_residual_servo_and_mapping_split():
    log = make_log(arms=("right",))
    log["right/pos_ik"] = log["right/pos_target"] + [0.002, 0.0, 0.0]  # IK residual 2 mm
    log["right/pos_actual"] = log["right/pos_ik"] + [0.0, 0.003, 0.0]  # servo error 3 mm
    ideal = log["right/frame_pos_target"] + [0.0, 0.0, 0.001]  # mapping error 1 mm
    e = scoring.tracking_error(SimLog.from_arrays(log), "right", ideal_pos=ideal)
    assert e["ik_mean_mm"] == pytest.approx(2.0) and e["ik_max_mm"] == pytest.approx(2.0)
    assert e["servo_rms_mm"] == pytest.approx(3.0)
    assert e["track_mean_mm"] == pytest.approx(math.sqrt(13.0))
    assert e["mapping_mean_mm"] == pytest.approx(1.0) and e["mapping_max_mm"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match=r"ideal_pos\['right'\]"):
        scoring.tracking_error(SimLog.from_arrays(log), "right", ideal_pos=ideal[:-1])


def test_orientation_error_of_known_rotation():
    log = make_log(arms=("right",))
    half = np.radians(30.0) / 2
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    q = np.concatenate([[np.cos(half)], np.sin(half) * axis])
    log["right/quat_actual"] = np.tile(q, (log["t"].size, 1))
    log["right/quat_actual"][::2] *= -1  # q and -q are the same rotation
    o = scoring.orientation_error(SimLog.from_arrays(log), "right")
    assert o["ori_mean_deg"] == pytest.approx(30.0, abs=1e-9)
    assert o["ori_max_deg"] == pytest.approx(30.0, abs=1e-9)
    tiny = np.array([np.cos(5e-7), np.sin(5e-7), 0.0, 0.0])  # 1e-6 rad
    assert scoring.quat_angle_deg(np.array([1.0, 0, 0, 0]), tiny) == pytest.approx(np.degrees(1e-6), rel=1e-6)


def test_t90_of_first_order_step_response():
    tau = 0.05
    log = make_log(arms=("right",))
    t = log["t"]
    i = round(1.5 / DT)  # target steps 0.2 -> 1.2 rad at sample i, after the warm-up
    q_cmd = np.where(np.arange(t.size) >= i, 1.2, 0.2)
    q_ach = np.where(t >= t[i - 1], 1.2 - 1.0 * np.exp(-(t - t[i - 1]) / tau), 0.2)
    log["right/hand_target"][:, 3] = q_cmd
    log["right/hand_actual"][:, 3] = q_ach
    log["right/hand_target"][i:, 7] = 1.5  # a step the joint never follows
    f = scoring.finger_error(SimLog.from_arrays(log), "right")
    assert f["finger_steps"] == 2 and f["finger_steps_settled"] == 1
    assert f["finger_t90_mean_ms"] == pytest.approx(tau * math.log(10) * 1000, abs=0.05)
    assert f["finger_err_rad_j00"] == 0.0
    after = t >= 1.0
    assert f["finger_err_rad_j07"] == pytest.approx(
        np.mean(after & (np.arange(t.size) >= i)) / np.mean(after)
    )


def test_score_run_is_flat_json_and_pools_arms():
    log = make_log(delay=0.1)
    log["left/pos_actual"] = log["left/pos_target"] + [0.0, 0.0, 0.002]
    frame_t = log["frame_t"]
    # 50 ms cold start inside the warm-up, then 0.1 / 0.3 ms alternating
    log["left/frame_compute_s"] = np.where(
        frame_t < 1.0, 0.05, np.where(np.arange(frame_t.size) % 2, 1e-4, 3e-4)
    )
    s = scoring.score_run(SimLog.from_arrays(log), task_result={"success": True, "time_to_success_s": 41.5})
    json.dumps(s, allow_nan=False)
    assert all(isinstance(v, (bool, int, float, str)) for v in s.values())
    assert s["left/track_mean_mm"] == pytest.approx(2.0)
    assert s["left/latency_ms"] == pytest.approx(0.0) and s["right/latency_ms"] == pytest.approx(100.0)
    assert s["latency_ms"] == pytest.approx(50.0)
    right = 2000 * RADIUS * math.sin(math.pi * 0.1 / PERIOD)
    assert s["track_mean_mm"] == pytest.approx((2.0 + right) / 2)
    assert s["track_max_mm"] == pytest.approx(right)
    assert s["left/processing_mean_ms"] == pytest.approx(0.2) and s[
        "left/processing_max_ms"
    ] == pytest.approx(0.3)
    assert s["processing_mean_ms"] == pytest.approx(0.25)  # per-frame max over the arms: 0.2 / 0.3 ms
    assert s["processing_max_ms"] == pytest.approx(0.3)
    assert s["counts/joint_velocity_clamped"] == 3 and s["counts/total"] == 4
    assert s["task/success"] is True and s["task/time_to_success_s"] == 41.5


def test_bad_logs_raise_naming_the_key():
    log = make_log(arms=("right",))
    del log["right/pos_ik"]
    with pytest.raises(KeyError, match="right/pos_ik"):
        scoring.score_run(log)
    log = make_log(arms=("right",))
    log["right/pos_actual"] = log["right/pos_actual"][:, :2]
    with pytest.raises(ValueError, match=r"right/pos_actual.*expected \(1500, 3\)"):
        scoring.score_run(log)
    with pytest.raises(ValueError, match="warm-up"):
        scoring.latency(SimLog.from_arrays(make_log(duration=1.2)), "right")
    with pytest.raises(KeyError, match="ideal_pos"):
        scoring.score_run(make_log(arms=("right",)), ideal_pos={"left": np.zeros((3, 3))})
    log = make_log(arms=("right",))
    log["counts/joint_velocity_clamped"] = np.array(2.5)
    with pytest.raises(ValueError, match="counts/joint_velocity_clamped"):
        SimLog.from_arrays(log)


def test_hand_coverage_end_to_end_error_and_minimum_length():
    log = make_log(delay=0.1)
    frames = log["frame_t"].size
    log["left/frame_hold"] = np.zeros(frames)
    log["right/frame_hold"] = (np.arange(frames) < 30).astype(float)  # the first second without a right hand
    ideal = {a: log[f"{a}/frame_pos_target"] for a in ("left", "right")}
    m = scoring.score_run(SimLog.from_arrays(log), ideal_pos=ideal)
    assert m["left/coverage"] == 1.0 and m["right/hands_missed"] == 30 and m["right/frames"] == frames
    assert m["hands_missed"] == 30 and m["coverage"] == pytest.approx(1 - 30 / (2 * frames))
    # the pilot's path vs the robot, at the same instants: the chord of the 100 ms lag, and its shift
    assert m["e2e_mean_mm"] == pytest.approx(2000 * RADIUS * np.sin(np.pi * 0.1 / PERIOD), rel=1e-3)
    assert m["e2e_latency_ms"] == pytest.approx(100.0, abs=2.0)
    assert m["track_mean_mm"] == pytest.approx(m["e2e_mean_mm"], rel=1e-2)  # the command is the ideal path here
    del log["left/frame_hold"], log["right/frame_hold"]
    assert "coverage" not in scoring.score_run(log)  # no hold flags, no hold counters: not guessed
    with pytest.raises(KeyError, match="left/frame_hold"):
        scoring.hand_coverage(SimLog.from_arrays(log), "left")
    assert scoring.min_frames_to_score(30.0, 1.0) == 47
    with pytest.raises(ValueError, match=r"pilot=x holds 46 frame\(s\) .* needs at least 47"):
        scoring.check_scoreable(46, 30.0, 1.0, "pilot=x")
    scoring.check_scoreable(47, 30.0, 1.0)
