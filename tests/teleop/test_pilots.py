"""Scripted pilots: move paths, disturbances, and their round trip through the mapping."""

from __future__ import annotations

import numpy as np
import pytest

from handkit.capture.records import FRAME_TIME_TOLERANCE, read_records, write_records
from handkit.hand.gestures import GESTURES
from handkit.hand.kinematics import forward_kinematics
from handkit.skeleton import bone_vectors
from handkit.teleop.mapping import MappingConfig, TeleopMapper, initial_commands
from handkit.teleop.pilots import MAX_JITTER_FRACTION, Dropout, frame_times, keyframe_pilot, move_pilot
from handkit.teleop.scenarios import (
    SHAPES,
    box_carry_keyframes,
    cup_insertion_keyframes,
    interpolate_keyframes,
    move_targets,
)
from handkit.teleop.types import ArmCommand


def robot_path(frames, cfg, **kw):
    m = TeleopMapper(cfg, **kw)
    outs = [m.step(f) for f in frames]
    return {a: np.stack([o[a].pos for o in outs]) for a in cfg.arms}, outs, m.counts


@pytest.mark.parametrize("shape", SHAPES)
def test_move_pilot_maps_to_the_reference_path(shape):
    cfg = MappingConfig(kp=(2.0, 2.0, 0.5))
    frames = move_pilot(shape, cfg, duration_s=5.0, gesture="C")
    assert len(frames) == 151 and all(len(f) == 2 for f in frames)
    t = np.array([f[0].t for f in frames])
    np.testing.assert_allclose(np.diff(t), 1 / 30)
    paths, outs, counts = robot_path(frames, cfg)
    for arm in cfg.arms:
        ref = move_targets(np.array(cfg.initial_pos[arm]), arm, shape, t, 5.0, 0.1)
        np.testing.assert_allclose(paths[arm], ref, atol=1e-12)
    np.testing.assert_allclose(
        paths["left"][37] - paths["left"][0], (paths["right"][37] - paths["right"][0]) * [1, -1, 1]
    )
    assert np.ptp(paths["right"], axis=0) == pytest.approx(
        [0.0, 0.2, 0.2 if shape != "figure8" else 0.1], abs=2e-3
    )
    np.testing.assert_allclose(outs[-1]["left"].quat, [1, 0, 0, 0], atol=1e-12)  # orientation held
    assert all(v == 0 for v in counts.values())
    # realistic hands: the gesture preset's bone lengths
    bones = np.linalg.norm(bone_vectors(frames[40][0].kp3d_rel), axis=-1)
    np.testing.assert_allclose(
        bones, np.linalg.norm(bone_vectors(forward_kinematics(GESTURES["C"])[0]), axis=-1)
    )


def test_noise_and_jitter_are_seeded():
    cfg = MappingConfig()
    clean = move_pilot("circle", cfg, duration_s=2.0)
    noisy = move_pilot("circle", cfg, duration_s=2.0, noise_mm=2.0, seed=3)
    again = move_pilot("circle", cfg, duration_s=2.0, noise_mm=2.0, seed=3)
    other = move_pilot("circle", cfg, duration_s=2.0, noise_mm=2.0, seed=4)
    abs_ = lambda fr: np.stack([r.kp3d for f in fr for r in f])
    np.testing.assert_array_equal(abs_(noisy), abs_(again))
    assert not np.array_equal(abs_(noisy), abs_(other))
    assert np.std(abs_(noisy) - abs_(clean)) == pytest.approx(2.0, rel=0.05)
    times = frame_times(10.0, 30.0, 0.01, np.random.default_rng(0))
    nominal = np.arange(301) / 30
    assert (
        times[0] == 0.0 and (np.diff(times) > 0).all() and np.abs(times - nominal).max() <= 0.45 / 30 + 1e-12
    )
    assert np.std(times - nominal) == pytest.approx(0.01, rel=0.15)
    jittered = move_pilot("circle", cfg, duration_s=2.0, jitter_s=0.01, seed=1)
    paths, _, _ = robot_path(jittered, cfg)  # the pose is the one at the shifted capture time
    t = np.array([f[0].t for f in jittered])
    ref = move_targets(np.array(cfg.initial_pos["right"]), "right", "circle", t, 5.0, 0.1)
    np.testing.assert_allclose(paths["right"], ref, atol=1e-12)


def test_dropouts_and_swaps():
    cfg = MappingConfig()
    frames = move_pilot(
        "circle",
        cfg,
        duration_s=3.0,
        dropouts=[Dropout(1.0, 1.5, "nan", side="left"), Dropout(2.0, 2.2)],
        swaps=[(2.5, 2.6)],
    )
    for i in (30, 44):  # t = 1.0 .. 1.4667: the left hand is NaN, the right one fine
        left = next(r for r in frames[i] if r.side == "left")
        assert not left.is_finite and next(r for r in frames[i] if r.side == "right").is_finite
    assert frames[45][0].is_finite and frames[45][1].is_finite
    assert [len(frames[i]) for i in (59, 60, 65, 66)] == [2, 0, 0, 2]  # t = 2.0 .. 2.1667 missing
    clean = move_pilot("circle", cfg, duration_s=3.0)
    assert [r.side for r in clean[75]] == ["left", "right"]
    assert [r.side for r in frames[75]] == ["right", "left"]  # t = 2.5: the same hands, labels swapped
    np.testing.assert_array_equal(frames[75][0].kp3d_rel, clean[75][0].kp3d_rel)
    _, outs, counts = robot_path(frames, cfg)
    assert counts["hand_nan"] == 15 and counts["hand_missing"] == 2 * 6
    assert outs[40]["left"].hold and not outs[40]["right"].hold
    np.testing.assert_array_equal(outs[40]["left"].pos, outs[29]["left"].pos)
    assert counts["position_step_clamped"] > 0  # the swapped hands jump 300 mm


def test_keyframe_pilot_reproduces_keyframes():
    cfg = MappingConfig(kp=0.5, arms=("right",))
    start = ArmCommand(np.array(cfg.initial_pos["right"]), np.array([1.0, 0, 0, 0]), np.zeros(6))
    lift = ArmCommand(start.pos + [0.0, 0.0, 0.1], start.quat, np.full(6, 0.6))
    kfs = [(0.0, {"right": start}), (1.0, {"right": lift}), (2.0, {"right": lift})]
    frames = keyframe_pilot(kfs, cfg)
    _, outs, counts = robot_path(frames, cfg, initial=kfs[0][1])
    np.testing.assert_allclose(outs[30]["right"].pos, lift.pos, atol=1e-9)
    np.testing.assert_allclose(outs[60]["right"].hand, lift.hand, atol=1e-9)
    assert all(v == 0 for v in counts.values())
    dropped = keyframe_pilot(kfs, cfg, dropouts=[Dropout(0.5, 2.5)])
    _, outs, _ = robot_path(dropped, cfg, initial=kfs[0][1])
    assert outs[-1]["right"].hold and outs[-1]["right"].pos[2] < lift.pos[2] - 0.04


def test_recorded_stream_file_drives_the_mapper_like_the_live_stream(tmp_path):
    cfg = MappingConfig()
    live = move_pilot(
        "figure8", cfg, duration_s=1.0, noise_mm=1.0, dropouts=[Dropout(0.3, 0.4, "nan")], seed=2
    )
    _, frames = read_records(write_records(tmp_path / "pilot.jsonl", live, pilot="figure8"))
    a, _, ca = robot_path(live, cfg)
    b, _, cb = robot_path(frames, cfg)
    for arm in cfg.arms:
        np.testing.assert_array_equal(a[arm], b[arm])
    assert ca == cb and ca["hand_nan"] == 6


@pytest.mark.parametrize("script", [box_carry_keyframes, cup_insertion_keyframes])
def test_task_keyframes_round_trip_through_the_pilot(script):
    cfg = MappingConfig()
    kfs = script(initial_commands(cfg))
    frames = keyframe_pilot(kfs, cfg)
    _, outs, counts = robot_path(frames, cfg, initial=kfs[0][1])
    for i in range(0, len(frames), 7):
        want = interpolate_keyframes(kfs, i / 30.0)
        for arm in cfg.arms:
            assert np.abs(outs[i][arm].pos - want[arm].pos).max() < 1e-6
            assert np.abs(outs[i][arm].hand - want[arm].hand).max() < 1e-9
    assert all(v == 0 for v in counts.values())


def test_maximally_jittered_stream_reads_back_by_frame(tmp_path):
    assert MAX_JITTER_FRACTION < FRAME_TIME_TOLERANCE
    live = move_pilot("circle", MappingConfig(), duration_s=1.0, jitter_s=1.0, seed=3)  # clipped to 0.45 period
    shift = np.array([f[0].t - f[0].frame / 30 for f in live])
    assert np.abs(shift).max() == pytest.approx(0.45 / 30)
    _, frames = read_records(write_records(tmp_path / "jitter.jsonl", live, fps=30.0), fps=30.0)
    assert [[r.frame for r in f] for f in frames] == [[r.frame for r in f] for f in live]
    assert [[r.t for r in f] for f in frames] == [[r.t for r in f] for f in live]
