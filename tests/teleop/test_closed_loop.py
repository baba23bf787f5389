"""Closed-loop perception pilot: geometry helpers, rendering, the crop -> network -> depth -> record
path (with an oracle network), and a scored closed-loop run through handkit-teleop."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from handkit.alignment import normalize_root_relative
from handkit.capture.estimators import UNTRAINED_SIZES, load_estimator, reference_bone_mm, untrained_estimator
from handkit.checkpoints import load_run_network
from handkit.codecs.heatmap_grid import to_heatmap_coords
from handkit.data.transforms import square_crop_affine, warp_points
from handkit.hand.shape import FOREARM_STUB, WRIST_RADIUS
from handkit.render import project
from handkit.skeleton import REFERENCE_BONES, ROOT_JOINTS
from handkit.teleop import closed_loop as CL
from handkit.teleop.mapping import MappingConfig
from handkit.teleop.pilots import move_pilot
from handkit.teleop.run import teleop
from tests.conftest import compose_config


def test_geometry_helpers_exact():
    angle = 0.3
    rot = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    src = np.random.default_rng(0).normal(size=(21, 3)) * 50
    r, t = CL.fit_rigid(src, src @ rot.T + [10.0, -5.0, 600.0])
    np.testing.assert_allclose(r, rot, atol=1e-12)
    np.testing.assert_allclose(t, [10.0, -5.0, 600.0], atol=1e-9)
    K = np.array([[100.0, 0.0, 64.0], [0.0, 100.0, 32.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(CL.back_project(np.array([74.0, 22.0]), 500.0, K), [50.0, -50.0, 500.0])
    depth = np.zeros((9, 9), np.uint16)
    depth[3:6, 3:6] = [[600, 601, 602], [603, 0, 2000], [2100, 604, 605]]
    # window 3 around (4, 4): 0 is invalid, 2000 / 2100 lie > 100 mm behind the nearest surface (600)
    assert CL.depth_at(depth, np.array([4.2, 3.8]), 3, near_mm=600.0, gap_mm=100.0) == 602.5
    assert np.isnan(CL.depth_at(depth, np.array([0.0, 0.0]), 3, near_mm=600.0, gap_mm=100.0))
    assert CL.nearest_surface_mm(depth, np.array([3.0, 3.0, 6.0, 6.0]), percentile=0.0) == 600.0
    K = CL.framing_intrinsics(np.array([[-100.0, 0.0, 500.0], [100.0, 50.0, 500.0]]), 64, margin_mm=50.0)
    uv = project(np.array([[-150.0, -50.0, 500.0], [150.0, 100.0, 500.0]]), K)  # the padded corners
    np.testing.assert_allclose(uv, [[-0.5, 15.5], [63.5, 47.5]])  # x fills the image edge to edge
    assert reference_bone_mm("middle_mcp_pip") > 20.0


@pytest.fixture(scope="module")
def sequence():
    truth = move_pilot("circle", MappingConfig(), duration_s=0.3, gesture="5")
    return CL.render_sequence(truth, "5", image_size=128, seed=1)


def test_render_sequence_shows_both_hands_with_depth(sequence):
    assert sequence.rgb.shape == (10, 128, 128, 3) and sequence.depth.dtype == np.uint16
    for i, recs in enumerate(sequence.truth):
        for rec in recs:
            box = sequence.boxes[rec.side][i]
            uv = project(rec.kp3d, sequence.K)
            assert (uv >= box[:2] - 2).all() and (uv <= box[2:] + 2).all()  # the joints lie in the mask box
            z = CL.depth_at(sequence.depth[i], project(rec.wrist, sequence.K), 5,
                            CL.nearest_surface_mm(sequence.depth[i], box), 100.0)
            assert WRIST_RADIUS - 2 <= rec.wrist[2] - z <= FOREARM_STUB[1] + 2  # wrist / forearm skin
    with pytest.raises(ValueError, match="frame 0 holds no hand"):
        CL.render_sequence([[]] + sequence.truth, "5")


class OracleNet:
    """Returns, crop by crop, the ground-truth normalised joints and a one-hot wrist heatmap (the
    pose network protocol of :class:`handkit.capture.estimators.PoseEstimator`: NumPy in and out)."""

    def __init__(self, joints: np.ndarray, wrist_hm: np.ndarray, size: int):
        self.joints, self.wrist_hm, self.size, self.used = np.asarray(joints), wrist_hm, size, 0

    def __call__(self, images):
        n, s = len(images), self.size // 4
        heat = np.zeros((n, 21, s, s), np.float32)
        for k, (x, y) in enumerate(np.rint(self.wrist_hm[self.used: self.used + n]).astype(int)):
            heat[k, 0, y, x] = 1.0
        out = {"heatmaps": heat, "kp3d_norm": self.joints[self.used: self.used + n]}
        self.used += n
        return out


def test_perception_path_recovers_the_truth_with_an_oracle_network(sequence):
    est = untrained_estimator()
    joints, wrist_hm = [], []
    for i, recs in enumerate(sequence.truth):
        for rec in recs:
            affine = square_crop_affine(sequence.boxes[rec.side][i], est.input_size, est.crop_enlarge)
            uv = warp_points(affine, project(rec.wrist, sequence.K)[None])[0]
            kp3d = rec.kp3d.copy()
            if rec.side == "left":  # the network sees left hands mirrored into right hands
                uv[0] = est.input_size - 1 - uv[0]
                kp3d[:, 0] *= -1
            norm, _, _ = normalize_root_relative(kp3d, ROOT_JOINTS["middle_mcp"], REFERENCE_BONES[est.scale_bone])
            joints.append(norm)
            wrist_hm.append(to_heatmap_coords(uv, est.heatmap_stride))
    est.network = OracleNet(np.stack(joints), np.stack(wrist_hm), est.input_size)
    stream, errors = CL.perceive_sequence(sequence, est, gesture="5", latency_frames=0)  # the oracle runs once
    est.network = OracleNet(np.stack(joints), np.stack(wrist_hm), est.input_size)
    on_surface, surface = CL.perceive_sequence(sequence, est, gesture="5", latency_frames=0, wrist_from="surface")
    # the whole visible surface instead of the wrist pixel: no hand lost; the wrist is off by a nearly
    # constant offset (the visible skin's centroid is not the joints': palm and forearm stub fill the
    # box), which the anchored mapping cancels
    assert surface["hands_missed"] == 0 and surface["pose_epe_mm"] < 1e-6 and surface["wrist_err_mean_mm"] < 40.0
    for side in ("left", "right"):
        off = np.array([next(r.wrist - t.wrist for r in f for t in truth if r.side == t.side == side)
                        for f, truth in zip(on_surface, sequence.truth)])
        assert off.std(axis=0).max() < 6.0, (side, off.std(axis=0))
    with pytest.raises(ValueError, match="wrist_from"):
        CL.perceive_sequence(sequence, est, wrist_from="palm")
    assert errors["hands_estimated"] == 20 and errors["hands_missed"] == 0
    assert errors["pose_epe_mm"] < 1e-6  # exact joints, the reference bone is the pilot's
    assert errors["wrist_err_mean_mm"] < 15.0  # heatmap quantisation (stride 4) + depth noise
    assert [[r.side for r in f] for f in stream] == [[r.side for r in f] for f in sequence.truth]
    assert all(r.gesture == "5" and r.score == 1.0 for f in stream for r in f)


def test_detector_boxes_replace_the_masks_and_unsided_or_spurious_hands_are_counted(sequence):
    """A detector (here one that reports the mask boxes, shuffled, with its own sides) feeds the same
    perception: with its boxes the stream equals the mask-box stream; a hand it gives no side is
    dropped (missed), one of a side absent from the frame is counted spurious."""
    from handkit.capture.estimators import Detector

    reference, ref_errors = CL.perceive_sequence(sequence, untrained_estimator(), gesture="5", latency_frames=0)
    calls = iter(range(len(sequence.rgb)))

    def run(_x, sides=(1, 0)):
        i = next(calls)
        boxes = np.stack([sequence.boxes["right"][i], sequence.boxes["left"][i]])
        return boxes, np.array([0.9, 0.8]), np.array(sides)

    # the Detector maps its letterboxed boxes back to the image; identity letterbox: input = frame size
    detector = Detector(sequence.rgb.shape[1], 0.3, "oracle boxes", run)
    stream, errors = CL.perceive_sequence(sequence, untrained_estimator(), gesture="5", detector=detector, latency_frames=0)
    assert errors == ref_errors and errors["hands_spurious"] == 0
    for got, want in zip(stream, reference):
        assert sorted(r.side for r in got) == sorted(r.side for r in want)
        for r in got:
            w = next(x for x in want if x.side == r.side)
            np.testing.assert_allclose(r.kp3d, w.kp3d, atol=1e-6)
    calls = iter(range(len(sequence.rgb)))
    detector._run = lambda x: run(x, sides=(1, -1))  # the left hand has no side: dropped, so missed
    stream, errors = CL.perceive_sequence(sequence, untrained_estimator(), gesture="5", detector=detector, latency_frames=0)
    assert not any(r.side == "left" for f in stream for r in f)
    assert errors["hands_missed"] == ref_errors["hands_missed"] + sum(r.side == "left" for f in reference for r in f)


def test_closed_loop_run_is_scored_and_flagged_untrained(tmp_path):
    cfg = compose_config("teleop", ["pilot=closed_loop", "pilot.ckpt_path=null", "robot=ur5_inspire",
                                    "scenario.duration_s=1.7"], tmp_path)
    record = teleop(cfg)
    m = record["metrics"]
    assert record["perception"] == "untrained" and record["perception_network"] == "untrained"
    assert m["perception/hands_estimated"] + m["perception/hands_missed"] == 52
    assert np.isfinite(m["track_mean_mm"]) and np.isfinite(m["latency_ms"])
    assert "right/mapping_mean_mm" in m  # the ideal path: perception error shows as mapping error
    # capture -> TCP: the perception's time per frame + mapping and IK + the TCP's delay behind the path
    assert m["perception/ms_per_frame"] > 0 and m["capture_to_tcp_ms"] == pytest.approx(
        m["perception/ms_per_frame"] + m["processing_mean_ms"] + m["e2e_latency_ms"])
    assert record["pilot_settings"]["wrist_from"] == "pixel"
    with pytest.raises(ValueError, match=r"scenario=box_carry \(task\) is drawn by pilot=.*, not pilot=closed_loop"):
        teleop(compose_config("teleop", ["pilot=closed_loop", "scenario=box_carry"], tmp_path / "box"))


def test_no_perceived_hand_is_a_scored_failure_and_a_short_run_a_clear_error(tmp_path, monkeypatch, caplog):
    def invisible(frames, gesture, image_size=128, seed=0):  # the hands never show: no box, no depth
        n = len(frames)
        return CL.RenderedSequence(np.zeros((n, 8, 8, 3), np.uint8), np.zeros((n, 8, 8), np.uint16), np.eye(3),
                                   {"right": np.full((n, 4), np.nan)}, [list(f) for f in frames])

    monkeypatch.setattr(CL, "render_sequence", invisible)
    cfg = compose_config("teleop", ["pilot=closed_loop", "robot=ur5_inspire", "scenario.duration_s=1.7"], tmp_path)
    m = teleop(cfg)["metrics"]
    assert m["perception/hands_estimated"] == 0 and m["perception/hands_missed"] == 52
    assert m["coverage"] == 0.0 and m["hands_missed"] == 52 and m["counts/mapping_hand_missing"] == 52
    assert (tmp_path / "log.npz").is_file() and "no control frame had a usable hand" in caplog.text
    with pytest.raises(ValueError, match=r"pilot=closed_loop: .* holds 16 frame\(s\) .* scoring needs at least 47"):
        teleop(compose_config("teleop", ["pilot=closed_loop", "scenario.duration_s=0.5"], tmp_path / "short"))


# --------------------------------------------------------------------------- checkpoints
TINY_TRAIN = [
    "preset=cpu", "data.input_size=32", "data.batch_size=4", "model.channels=8", "model.part_channels=8",
    "model.fc_hidden=16", "model.hourglass_depth=2", "logger=csv", "trainer.val_check_interval=1",
    "~callbacks.progress", "trainer.max_steps=1",
]


class CodeOnLoad:
    """Unpickling this runs code: ``open(marker, "w")`` creates a file, ``os.system`` another."""

    def __init__(self, call):
        self.call = call

    def __reduce__(self):
        return self.call


def test_crafted_checkpoint_is_refused_and_runs_nothing(tmp_path):
    from omegaconf import OmegaConf

    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    data = {"input_size": 64, "heatmap_stride": 4, "crop_enlarge": 1.2, "scale_bone": "middle_mcp_pip"}
    OmegaConf.save({"model": {"name": "pose3dnet", **UNTRAINED_SIZES}, "data": data}, run_dir / "config.yaml")
    opened, shell = tmp_path / "opened", tmp_path / "shell"
    ckpt = run_dir / "checkpoints" / "evil.ckpt"
    torch.save({"state_dict": {"model.x": torch.zeros(1)},
                "hyper_parameters": [CodeOnLoad((open, (str(opened), "w"))),
                                     CodeOnLoad((os.system, (f"touch {shell}",)))]}, ckpt)
    with pytest.raises(ValueError, match=r"evil\.ckpt holds objects other than tensors .*weights_only=True"):
        load_estimator(ckpt)
    assert not opened.exists() and not shell.exists()  # nothing ran


def test_a_real_lightning_checkpoint_loads_with_weights_only(tmp_path):
    from omegaconf import OmegaConf

    from handkit.cli.common import build_trainer
    from handkit.config import build
    from handkit.data.synth import generate_dataset

    data = generate_dataset(tmp_path / "crops", n=12, seed=3, kind="crops", image_size=64, progress=False)
    out = tmp_path / "run"
    cfg = compose_config("train", ["experiment=pose3d_full", f"data.root={data}", *TINY_TRAIN], out)
    out.mkdir()
    (out / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))  # as handkit-train writes it
    datamodule, task = build(cfg)
    build_trainer(cfg).fit(task, datamodule=datamodule)  # one step; the run's checkpoint callback saves
    ckpt = out / "checkpoints" / "last.ckpt"
    saved = torch.load(ckpt, map_location="cpu", weights_only=True)  # the whole Lightning file, hparams included
    assert saved["hyper_parameters"]["monitor"] == "val/auc_20_50" and saved["optimizer_states"]
    net, _ = load_run_network(ckpt)
    for k, v in net.state_dict().items():
        torch.testing.assert_close(v, saved["state_dict"][f"model.{k}"])
    est = load_estimator(ckpt)  # fp32: the same network with its conv-BN pairs folded
    assert est.trained and est.input_size == 32 and est.source == str(ckpt.resolve())
    x = torch.randn(2, 3, 32, 32)
    with torch.no_grad():
        want = net.eval()(x)["kp3d_norm"].numpy()
    np.testing.assert_allclose(est.network(x.numpy())["kp3d_norm"], want, rtol=1e-4, atol=1e-5)


def test_the_closed_loop_perceives_with_the_shipped_pose_model_by_default(tmp_path):
    record = teleop(compose_config("teleop", ["pilot=closed_loop", "robot=ur5_inspire", "scenario.duration_s=1.7"],
                                   tmp_path))
    assert record["perception"] == "trained" and record["perception_network"].endswith("hand_pose3d.onnx")
    m = record["metrics"]
    assert m["perception/hands_missed"] == 0 and m["perception/hands_estimated"] == 52
