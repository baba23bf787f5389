"""The capture chain end to end: a rendered clip -> handkit-capture (both backends) -> records that
read back, an annotated video, a summary; a corrupt frame keeps what was written before it."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from data_tools.synth_video import write_synth_video
from handkit.capture.backends import create_backend
from handkit.capture.backends.mediapipe_hands import INSTALL_HINT, mediapipe_available
from handkit.capture.filters import HandFilter
from handkit.capture.pipeline import CapturePipeline, pinhole_intrinsics, run_capture
from handkit.capture.records import read_records
from handkit.capture.sources import CaptureSourceError, VideoSource
from handkit.capture.tracking import HandTracker
from handkit.capture.types import Frame, HandDetection
from handkit.cli.capture import capture
from handkit.config import compose_config as compose_plain
from handkit.export import export_onnx
from handkit.hand.gestures import GESTURES
from handkit.hand.kinematics import forward_kinematics
from handkit.models import create_model
from tests.conftest import compose_config

needs_mediapipe = pytest.mark.skipif(not mediapipe_available(), reason=f"MediaPipe not installed: {INSTALL_HINT}")


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> tuple[Path, Path]:
    """3 s of both hands tracing a circle at 256² px (91 frames) and its truth records."""
    root = tmp_path_factory.mktemp("clip")
    write_synth_video(root / "clip.mp4", seconds=3.0, size=256, truth=root / "truth.jsonl")
    return root / "clip.mp4", root / "truth.jsonl"


def _nearest_side_errors(frames, truth) -> tuple[int, int]:
    """(records whose wrist is nearest the true wrist of their own side, records compared)."""
    right = total = 0
    for recs, true in zip(frames, truth):
        for rec in recs:
            by_side = {t.side: np.linalg.norm(t.wrist[:2] - rec.wrist[:2]) for t in true}
            right += min(by_side, key=by_side.get) == rec.side
            total += 1
    return right, total


@needs_mediapipe
def test_mediapipe_capture_of_a_clip_writes_records_video_and_summary(tmp_path, clip):
    video, truth_path = clip
    cfg = compose_config("capture", [f"source={video}", "backend=mediapipe"], tmp_path / "run")
    summary = capture(cfg)
    out = tmp_path / "run"
    header, frames = read_records(out / "records.jsonl")  # the reader teleop uses
    _, truth = read_records(truth_path)
    assert header["backend"].startswith("mediapipe") and header["source"]["kind"] == "video"
    assert summary["frames"] == len(truth) == 91
    n_records = sum(len(f) for f in frames)
    assert n_records == sum(summary["records"].values()) >= 0.8 * 2 * 91  # both hands in most frames
    right, total = _nearest_side_errors(frames, truth)
    assert right == total  # every record carries the side of the hand it sits on
    rec = next(r for f in frames for r in f)
    assert rec.wrist_source == "size_prior" and rec.box is not None and rec.kp2d.shape == (21, 2)
    cap = cv2.VideoCapture(str(out / "annotated.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 91
    saved = json.loads((out / "summary.json").read_text())
    assert set(saved["ms_per_frame"]) == {"backend", "track", "wrist", "filter"} and saved["fps"] > 0


@needs_mediapipe
def test_teleop_capture_pilot_drives_the_robot_from_the_clip(tmp_path, clip):
    from handkit.teleop.run import teleop

    record = teleop(compose_config("teleop", ["pilot=capture", f"pilot.source={clip[0]}", "pilot.backend=mediapipe"],
                                   tmp_path / "teleop"))
    m = record["metrics"]
    assert record["pilot"] == "capture" and record["perception"] == "capture"
    assert record["perception_network"].startswith("mediapipe")
    # the score says how much of the run had a hand beside the tracking error
    assert 0.8 < m["coverage"] <= 1.0 and m["hands_missed"] == m["left/hands_missed"] + m["right/hands_missed"]
    assert np.isfinite(m["track_mean_mm"]) and m["perception/hands_estimated"] >= 0.8 * 2 * 91


def _write_run(root: Path, model_cfg: dict, data_cfg: dict, model) -> Path:
    """A training-run folder as handkit-train leaves it: config.yaml + checkpoints/last.ckpt."""
    (root / "checkpoints").mkdir(parents=True)
    OmegaConf.save({"model": model_cfg, "data": data_cfg}, root / "config.yaml")
    torch.save({"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()}}, root / "checkpoints" / "last.ckpt")
    return root / "checkpoints" / "last.ckpt"


@pytest.fixture(scope="module")
def handkit_runs(tmp_path_factory) -> dict[str, Path]:
    """Untrained CPU-preset-sized DuHandLocNet (two classes) and 3DHandPoseNet run checkpoints, and the
    detector's ONNX export (the chain's mechanics; the slow test trains them)."""
    root = tmp_path_factory.mktemp("runs")
    det_cfg = OmegaConf.to_container(compose_plain("train", ["experiment=det_duhandlocnet_sides", "preset=cpu"]).model,
                                     resolve=True)
    pose_cfg = OmegaConf.to_container(compose_plain("train", ["experiment=pose3d_full", "preset=cpu"]).model, resolve=True)
    torch.manual_seed(0)
    det = create_model(**{k: v for k, v in det_cfg.items() if k != "_target_"}).eval()
    pose = create_model(**{k: v for k, v in pose_cfg.items() if k != "_target_"}).eval()
    det_ckpt = _write_run(root / "det", det_cfg, {"input_size": 128}, det)
    pose_ckpt = _write_run(root / "pose", pose_cfg, {"input_size": 64, "crop_enlarge": 1.2,
                                                     "scale_bone": "middle_mcp_pip", "canonical_side": "right"}, pose)
    onnx = export_onnx(det, root / "det.onnx", 128, k=10)
    return {"detector": det_ckpt, "pose": pose_ckpt, "onnx": onnx}


@pytest.mark.parametrize("detector", ["detector", "onnx"])
def test_handkit_backend_capture_runs_the_chain(tmp_path, clip, handkit_runs, detector):
    video, _ = clip
    over = [f"source={video}", "backend=handkit", f"backends.handkit.detector={handkit_runs[detector]}",
            f"backends.handkit.pose={handkit_runs['pose']}", "backends.handkit.score_threshold=0.0",
            "tracker.min_hits=1", "max_frames=6"]
    summary = capture(compose_config("capture", over, tmp_path / "run"))
    _, frames = read_records(tmp_path / "run" / "records.jsonl")
    assert summary["frames"] == 6 and summary["backend"].startswith("handkit")
    # an untrained detector with no score threshold proposes its top hands in every frame: the
    # two-class head gives them sides, the pose net joints, K (60° pinhole) + the hand size the wrist
    assert summary["detections"] == 12 and sum(summary["records"].values()) == sum(len(f) for f in frames) > 0
    rec = next(r for f in frames for r in f)
    assert np.isfinite(rec.kp3d).all() and rec.wrist_source == "size_prior"


class ScriptedBackend:
    """A backend that reports one right hand at a fixed place in every frame."""

    name = "scripted"

    def detect(self, frame: Frame) -> list[HandDetection]:
        local, _ = forward_kinematics(GESTURES["5"], side="right")  # (21, 3) mm, wrist at the origin
        kp2d = 30.0 + local[:, :2] / 8.0
        return [HandDetection(np.array([15.0, 15.0, 45.0, 45.0]), "right", 0.9, kp2d, local - local[0])]


def test_corrupt_frame_stops_the_run_naming_it_and_keeps_the_records_before(tmp_path):
    path = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (64, 48))
    rng = np.random.default_rng(0)
    for _ in range(20):
        writer.write(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    writer.release()
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 2000] = np.random.default_rng(1).integers(0, 255, 2000, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))
    pipeline = CapturePipeline(ScriptedBackend(), HandTracker(min_hits=1), HandFilter(1.0, 0.05), fps=30.0)
    with pytest.raises(CaptureSourceError, match=r"clip\.mp4: frame (\d+)") as info:
        run_capture(pipeline, VideoSource(path), tmp_path / "records.jsonl", tmp_path / "annotated", progress=False)
    bad = int(str(info.value).split("frame ")[1].split(":")[0])
    _, frames = read_records(tmp_path / "records.jsonl")  # kept, and readable
    assert 0 < bad < 20 and len(frames) == bad and all(len(f) == 1 for f in frames)
    assert len(list((tmp_path / "annotated").glob("*.png"))) == bad


def test_pipeline_without_intrinsics_uses_the_pinhole_and_filters(tmp_path):
    K = pinhole_intrinsics(64, 48, 60.0)
    assert K[0, 0] == pytest.approx(32 / np.tan(np.radians(30))) and K[0, 2] == 31.5
    pipeline = CapturePipeline(ScriptedBackend(), HandTracker(min_hits=2), None, fps=30.0)
    frames = [Frame(i, i / 30, np.zeros((48, 64, 3), np.uint8)) for i in range(4)]
    out = [pipeline.process(f)[0] for f in frames]
    assert [len(r) for r in out] == [0, 1, 1, 1]  # confirmed on the second sighting (min_hits=2)
    assert out[1][0].t == pytest.approx(1 / 30) and out[1][0].side == "right"
    assert pipeline.summary(1.0)["unconfirmed"] == 1


def test_unknown_backend_is_named():
    with pytest.raises(KeyError, match="unknown capture backend 'nope'"):
        create_backend("nope")


def test_the_shipped_handkit_models_capture_the_clip_by_default(tmp_path, clip):
    """``handkit-capture source=clip.mp4 backend=handkit`` with no model named: the detector and pose
    net that ship with handkit (ONNX Runtime) find both hands in nearly every frame, each record on
    its own side (measured: 90 of 91 frames, 178 records, 178 on the right side)."""
    video, truth_path = clip
    summary = capture(compose_config("capture", [f"source={video}", "backend=handkit"], tmp_path / "run"))
    _, frames = read_records(tmp_path / "run" / "records.jsonl")
    _, truth = read_records(truth_path)
    assert summary["frames"] == 91 and summary["backend"].startswith("handkit detector=hand_detector.onnx")
    assert sum(len(f) == 2 for f in frames) >= 0.85 * 91  # both hands
    right, total = _nearest_side_errors(frames, truth)
    assert total >= 0.85 * 2 * 91 and right == total
    assert (tmp_path / "run" / "annotated.mp4").is_file()


@needs_mediapipe
def test_a_folder_of_unrelated_photos_of_different_sizes_gives_records_naming_each_image(tmp_path, clip):
    """Two frames of the clip saved as photos (one cropped to another size) and one photo alone: each
    image is captured afresh, every record names its image, the header lists them in order, and the
    annotated output is one PNG per image at that image's own size."""
    cap = cv2.VideoCapture(str(clip[0]))
    shots = []
    for _ in range(46):
        shots.append(cap.read()[1])
    cap.release()
    photos = tmp_path / "photos"
    photos.mkdir()
    cv2.imwrite(str(photos / "IMG_2.png"), shots[0])
    cv2.imwrite(str(photos / "IMG_10.jpg"), shots[45][16:240, :200])  # 200 x 224 px
    summary = capture(compose_config("capture", [f"source={photos}", "backend=mediapipe"], tmp_path / "run"))
    header, frames = read_records(tmp_path / "run" / "records.jsonl")
    assert header["mode"] == "stills" and summary["mode"] == "stills"
    assert header["source"]["files"] == ["IMG_2.png", "IMG_10.jpg"]  # natural order
    assert [{r.source for r in f} for f in frames] == [{"IMG_2.png"}, {"IMG_10.jpg"}]
    assert all(len(f) >= 1 for f in frames)  # seen once each, recorded (no tracker confirmation wait)
    sheet = tmp_path / "run" / "annotated"
    assert sorted(p.name for p in sheet.glob("*.png")) == ["IMG_10.png", "IMG_2.png"]
    assert cv2.imread(str(sheet / "IMG_10.png")).shape[:2] == (224, 200)
    assert cv2.imread(str(sheet / "IMG_2.png")).shape[:2] == (256, 256)
    one = capture(compose_config("capture", [f"source={photos / 'IMG_2.png'}", "backend=mediapipe"], tmp_path / "one"))
    _, frames = read_records(tmp_path / "one" / "records.jsonl")
    assert sum(one["records"].values()) == len(frames[0]) >= 1 and frames[0][0].source == "IMG_2.png"
