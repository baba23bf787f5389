"""Scoring a capture backend on a dataset (handkit.capture.evaluate, ``handkit-eval backend=...``):
the matching with fake detections, the miss counts and the mm alignment with a fake backend that
returns the ground truth, and MediaPipe end to end on synthetic crops (skipped without MediaPipe)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handkit.boxes import box_iou
from handkit.capture.evaluate import evaluate_backend, match_hands, normalised_prediction
from handkit.capture.types import HandDetection
from handkit.data.schema import column_array, read_dataset
from handkit.metrics.record import read_metrics
from handkit.skeleton import NUM_HAND_JOINTS, WRIST
from tests.conftest import compose_config

METRIC = {"name": "handkit_root_scale", "alignment": "root_scale", "root_joint": "middle_mcp",
          "scale_bone": "middle_mcp_pip", "palm_root": False, "keypoints": None, "curve_mm": [0.0, 50.0, 20],
          "auc_mm": [[20.0, 50.0, 15], [0.0, 50.0, 20]], "min_valid_points": 1}


def _det(box, side="right", wrist=None, kp3d_rel=None) -> HandDetection:
    box = np.asarray(box, np.float64)
    kp2d = np.tile((box[:2] + box[2:]) / 2, (NUM_HAND_JOINTS, 1))
    if wrist is not None:
        kp2d[WRIST] = wrist
    kp3d = np.zeros((NUM_HAND_JOINTS, 3)) if kp3d_rel is None else kp3d_rel
    return HandDetection(box, side, 0.9, kp2d, kp3d)


# ----------------------------------------------------------------------------- matching
def test_box_iou():
    assert box_iou([0, 0, 10, 10], [0, 0, 10, 10]) == 1.0
    assert box_iou([0, 0, 10, 10], [5, 0, 15, 10]) == pytest.approx(50 / 150)
    assert box_iou([0, 0, 10, 10], [20, 20, 30, 30]) == 0.0
    assert box_iou([0, 0, 10, 10], [np.nan, 0, 10, 10]) == 0.0


def test_match_prefers_the_same_side_then_the_larger_overlap():
    boxes = np.array([[0, 0, 100, 100], [60, 0, 160, 100]], float)
    sides = ["left", "right"]
    wrists = np.full((2, 2), np.nan)
    # the detection over the left hand's box says "right"; the other, nearer the right box, says "left"
    dets = [_det([0, 0, 100, 100], "right"), _det([50, 0, 150, 100], "left")]
    # by overlap alone, GT 0 takes detection 0 (IoU 1); sides first: GT 0 (left) <- det 1, GT 1 (right) <- det 0
    assert match_hands(boxes, sides, wrists, dets) == [1, 0]
    # an unknown side is compatible with both: overlap decides
    assert match_hands(boxes, ["unknown", "unknown"], wrists, dets) == [0, 1]


def test_match_is_one_to_one_and_gated():
    boxes = np.array([[0, 0, 100, 100], [10, 0, 110, 100]], float)
    dets = [_det([0, 0, 100, 100], "right")]
    assert match_hands(boxes, ["right", "right"], np.full((2, 2), np.nan), dets) == [0, None]
    # a detection far from every hand matches none
    far = [_det([300, 300, 400, 400], "right")]
    assert match_hands(boxes[:1], ["right"], np.full((1, 2), np.nan), far) == [None]
    # below the IoU gate, the wrist gate still admits a detection whose wrist is at the annotated wrist
    off = [_det([90, 90, 200, 200], "right", wrist=(50, 95))]
    assert box_iou(boxes[0], off[0].box) < 0.1
    assert match_hands(boxes[:1], ["right"], np.array([[50.0, 95.0]]), off) == [0]
    assert match_hands(boxes[:1], ["right"], np.array([[50.0, 10.0]]), off, wrist_gate=0.5) == [None]
    # a side mismatch is still a match when it is the only admissible detection
    assert match_hands(boxes[:1], ["left"], np.full((1, 2), np.nan), dets) == [0]
    assert match_hands(np.zeros((0, 4)), [], np.zeros((0, 2)), dets) == []


# ----------------------------------------------------------------------------- a fake backend
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """8 synthetic 64 px crops, all in the test split."""
    from handkit.data.synth import generate_dataset

    return generate_dataset(tmp_path_factory.mktemp("data") / "tiny", n=8, seed=1, kind="crops", image_size=64,
                            split_fractions=(0.0, 0.0, 1.0), progress=False)


class GroundTruthBackend:
    """Returns each image's ground-truth hand as a detection (wrist-relative mm, camera axes) for
    the images in ``found``, plus one far-away extra detection on ``extra``."""

    name = "ground-truth fake"

    def __init__(self, root, found, extra=None, side_of=None):
        ds = read_dataset(root)
        paths = dict(zip(ds.samples.column("sample_id").to_pylist(), ds.samples.column("image_path").to_pylist()))
        kp3d = column_array(ds.instances, "instances", "kp3d")
        kp2d = column_array(ds.instances, "instances", "kp2d")
        boxes = column_array(ds.instances, "instances", "bbox_xyxy")
        sides = ds.instances.column("hand_side").to_pylist()
        self.by_image = {}
        for i, sid in enumerate(ds.instances.column("sample_id").to_pylist()):
            side = (side_of or {}).get(paths[sid], sides[i])
            self.by_image[paths[sid]] = HandDetection(boxes[i], side, 1.0, kp2d[i], kp3d[i] - kp3d[i, WRIST])
        self.order = sorted(self.by_image)
        self.found = {self.order[k] for k in found}
        self.extra = None if extra is None else self.order[extra]
        self.resets = 0

    def reset(self):
        self.resets += 1

    def detect(self, frame):
        dets = [self.by_image[frame.name]] if frame.name in self.found else []
        if frame.name == self.extra:
            dets.append(_det([0, 0, 2, 2], "left", wrist=(1, 1)))
        return dets


def test_perfect_mm_predictions_score_zero_and_misses_are_counted(tiny):
    backend = GroundTruthBackend(tiny, found=[0, 2, 4], extra=2)
    out = evaluate_backend(backend, tiny, "test", METRIC)
    c = out["counts"]
    assert c["images"] == 8 and backend.resets == 8  # every image scored on its own
    assert (c["hands_total"], c["hands_matched"], c["hands_missed"]) == (8, 3, 5)
    assert c["detection_rate"] == pytest.approx(3 / 8) and c["extra_detections"] == 1 and c["detections"] == 4
    assert c["side_mismatches"] == 0 and c["pred3d_nonfinite"] == 0
    p3, p2 = out["pose3d"], out["pose2d"]
    # the ground truth in wrist-relative mm, normalised by its own bone, is exact under root_scale
    assert p3["num_samples"] == 3 and p3["mean_epe_mm"] < 1e-3 and p3["auc_20_50"] == pytest.approx(1.0)
    assert p2["num_samples"] == 3 and p2["pck2d@0.2_bbox"] == 1.0 and p2["epe2d_px"] < 1e-3
    assert p2["auc2d_0_30px"] == pytest.approx(0.95)  # MMPose's AUC grid stops one step short of 1
    for alignment in ("root_ratio", "procrustes", "centroid_scale"):
        m = evaluate_backend(backend, tiny, "test", {**METRIC, "alignment": alignment})["pose3d"]
        assert m["mean_epe_mm"] < 1e-3, alignment
    with pytest.raises(ValueError, match="alignment=none"):
        evaluate_backend(backend, tiny, "test", {**METRIC, "alignment": "none"})
    with pytest.raises(ValueError, match="no hands"):
        evaluate_backend(backend, tiny, "train", METRIC)


def test_root_scale_needs_the_normalised_pose_not_raw_mm():
    """Why the backend's mm are normalised first: root_scale multiplies by the GT bone length."""
    from handkit.metrics.pose3d import score_pose3d

    rng = np.random.default_rng(0)
    gt = rng.normal(0, 40, (4, NUM_HAND_JOINTS, 3)) + [0, 0, 500]
    rel_mm = gt - gt[:, WRIST : WRIST + 1]
    ok = np.ones(gt.shape[:2], bool)
    good = score_pose3d(normalised_prediction(rel_mm, "middle_mcp", "middle_mcp_pip"), gt, ok, METRIC)
    raw = score_pose3d(rel_mm, gt, ok, METRIC)
    assert good["mean_epe_mm"] < 1e-6 and raw["mean_epe_mm"] > 100


def test_side_mismatch_is_counted_and_scored(tiny):
    backend = GroundTruthBackend(tiny, found=range(8))
    flipped = {p: ("left" if d.side == "right" else "right") for p, d in backend.by_image.items()}
    backend = GroundTruthBackend(tiny, found=range(8), side_of=flipped)
    c = evaluate_backend(backend, tiny, "test", METRIC)["counts"]
    assert c["hands_matched"] == 8 and c["side_mismatches"] == 8 and c["detection_rate"] == 1.0


def test_handkit_eval_backend_record_and_report_row(tiny, tmp_path, monkeypatch):
    """The CLI path with the fake backend: a Pose3DTask record labelled as the backend, and its own
    row in the ablation table beside a network run scored by the same protocol."""
    from handkit.capture import backends
    from handkit.cli.eval import evaluate
    from handkit.metrics.record import write_metrics
    from handkit.reports.tables import collect_runs, pose3d_ablation

    monkeypatch.setattr(backends, "list_backends", lambda: ["fake", "mediapipe", "handkit"])
    monkeypatch.setattr(backends, "create_backend", lambda name, **kw: GroundTruthBackend(tiny, found=[1, 3, 5, 7]))
    out = tmp_path / "eval_fake"
    rec = evaluate(compose_config("eval", ["backend=fake", "data=pose3d_folder", f"data.root={tiny}"], out))
    saved = read_metrics(out)
    assert saved["task"] == "Pose3DTask" and saved["experiment"] == "fake" and saved["method"] == "ground-truth fake"
    m = saved["metrics"]["test"]
    assert m["detection_rate"] == 0.5 and m["hands_missed"] == 4 and m["mean_epe_mm"] < 1e-3
    assert saved["protocol"]["name"] == "handkit_root_scale" and saved["summary"]["counts"]["hands_total"] == 8
    assert rec["metrics"] == saved["metrics"]
    # refused: a detection protocol, a checkpoint beside the backend, no dataset
    with pytest.raises(ValueError, match="detection protocol"):
        evaluate(compose_config("eval", ["backend=fake", "protocol=egohands", "data=pose3d_folder",
                                         f"data.root={tiny}"], tmp_path / "e1"))
    with pytest.raises(ValueError, match="drop ckpt_path"):
        evaluate(compose_config("eval", ["backend=fake", "ckpt_path=x.ckpt", "data=pose3d_folder",
                                         f"data.root={tiny}"], tmp_path / "e2"))
    with pytest.raises(ValueError, match="needs a dataset"):
        evaluate(compose_config("eval", ["backend=fake"], tmp_path / "e3"))
    with pytest.raises(ValueError, match="not a capture backend"):
        evaluate(compose_config("eval", ["backend=nope", "data=pose3d_folder", f"data.root={tiny}"], tmp_path / "e4"))

    net = {"task": "Pose3DTask", "experiment": "pose3d_full", "dataset": str(tiny), "protocol": saved["protocol"],
           "metrics": {"test": {"auc_20_50": 0.5, "pck@20": 0.4, "mean_epe_mm": 30.0, "median_epe_mm": 28.0}},
           "curves": {}, "summary": {"model": {"cascade": True}, "loss": {"use_bone_loss": True}, "global_step": 4}}
    write_metrics(tmp_path / "net", net)
    pose3d_ablation(collect_runs([tmp_path / "net", out]), tmp_path / "rep")
    md = (tmp_path / "rep" / "pose3d_ablation.md").read_text()
    row = next(line for line in md.splitlines() if "ground-truth fake" in line)
    assert "capture backend fake [ground-truth fake], 4/8 hands found" in row and "| yes" not in row
    assert "4 missed hands are not in its averages" in md
    assert md.index("3DHandPoseNet (cascade + bone)") < md.index("capture backend fake")


# ----------------------------------------------------------------------------- MediaPipe end to end
def test_mediapipe_end_to_end_on_synthetic_crops(tmp_path):
    from handkit.capture.backends.mediapipe_hands import INSTALL_HINT, mediapipe_available

    if not mediapipe_available():
        pytest.skip(f"MediaPipe is not installed: {INSTALL_HINT}")
    from handkit.cli.eval import evaluate
    from handkit.data.synth import generate_dataset
    from handkit.reports.tables import collect_runs, pose3d_ablation

    root = generate_dataset(tmp_path / "crops", n=32, seed=0, kind="crops", image_size=256,
                            split_fractions=(0.0, 0.0, 1.0), max_tilt_deg=40, progress=False)
    recs = {}
    for protocol in ("freihand", "as_trained"):
        out = tmp_path / f"mp_{protocol}"
        evaluate(compose_config("eval", ["backend=mediapipe", f"protocol={protocol}", "data=pose3d_folder",
                                         f"data.root={root}"], out))
        recs[protocol] = rec = read_metrics(out)
        assert rec["task"] == "Pose3DTask" and rec["experiment"] == "mediapipe"
        assert rec["method"].startswith("mediapipe-hands-") and rec["label"] == "MediaPipe Hands (pretrained)"
        assert rec["summary"]["backend_settings"]["static_image_mode"] is True
        m = rec["metrics"]["test"]
        assert 0.0 < m["detection_rate"] <= 1.0 and m["hands_total"] == 32
        assert m["hands_missed"] == 32 - m["hands_matched"] and m["hands_matched"] >= 8
        assert 0.0 <= m["auc_20_50"] <= 1.0 and 0.0 < m["mean_epe_mm"] < 60.0
        assert 0.5 <= m["pck2d@0.2_bbox"] <= 1.0 and 0.0 < m["auc2d_0_30px"] < 0.95 and 0.0 < m["epe2d_px"] < 40.0
        assert all(math.isfinite(v) for v in m.values())
    assert recs["freihand"]["protocol"]["name"] == "freihand_procrustes"
    assert recs["as_trained"]["protocol"]["alignment"] == "root_scale"
    # Procrustes also removes the rotation: never a worse EPE than root + scale
    assert recs["freihand"]["metrics"]["test"]["mean_epe_mm"] <= recs["as_trained"]["metrics"]["test"]["mean_epe_mm"]
    pose3d_ablation(collect_runs([tmp_path / "mp_as_trained"]), tmp_path / "rep")
    assert "MediaPipe Hands (pretrained) [mediapipe-hands-" in (tmp_path / "rep" / "pose3d_ablation.md").read_text()
