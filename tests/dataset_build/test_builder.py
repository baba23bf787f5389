"""build-3mhand / build-dualhands from synthetic recording sessions: proposals with provenance,
splits, checks, card, validation, and the detection / gesture experiments training on the result."""

from __future__ import annotations

import json

import numpy as np
import pytest

from data_tools.build.builder import build_dataset
from data_tools.build.checks import ChecksFailed
from data_tools.fixtures.session import write_session
from handkit.capture.types import HandDetection
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset


class _Oracle:
    """A stand-in backend: the session's true boxes and sides (what a perfect detector proposes)."""

    def __init__(self, *sessions):
        self.truth = {}
        for s in sessions:
            for fr in json.loads((s / "truth.json").read_text())["frames"]:
                self.truth[f"{s.name}#{fr['index']}"] = fr["hands"]

    def detect(self, frame):  # frames are named <session>#<index>
        nan = np.full((21, 2), np.nan)
        return [HandDetection(np.array(h["box"]), h["side"], 0.8, nan, np.full((21, 3), np.nan))
                for h in self.truth.get(frame.name, [])]


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    root = tmp_path_factory.mktemp("sessions")
    a = write_session(root / "s01_vo", 8, kind="3mhand", image_size=96, subjects=("s01",), frames_per_range=4,
                      drop_depth=(6,))
    b = write_session(root / "s02_vs", 8, kind="3mhand", image_size=96, subjects=("s02",), viewpoints=("VS",),
                      seed=1, frames_per_range=4)
    return a, b


def test_build_3mhand_with_proposals_splits_by_subject_and_validates(sessions, tmp_path):
    out = tmp_path / "3mhand"
    before = sorted((p.relative_to(sessions[0]), p.stat().st_mtime_ns) for p in sessions[0].rglob("*"))
    summary = build_dataset(sessions, out, "3mhand", classes="synth_presets", backend=_Oracle(*sessions),
                            backend_source="oracle", test_subjects=["s02"])
    assert validate_dataset(out) == []
    ds = read_dataset(out)
    split = dict(zip(ds.samples.column("sequence").to_pylist(), ds.samples.column("split").to_pylist()))
    assert split == {"s01": "train", "s02": "test"}
    inst = ds.instances.to_pylist()
    assert summary["hands_proposed"] == len(inst) > 0
    assert {r["proposal_source"] for r in inst} == {"oracle"} and {r["review_state"] for r in inst} == {"proposed"}
    assert {r["bbox_source"] for r in inst} == {"model"} and all(r["score"] == pytest.approx(0.8) for r in inst)
    assert all(r["gesture"] is not None for r in inst)  # the sheet's gesture on every 3MHand hand
    gestures = ds.samples.column("gesture").to_pylist()
    assert gestures[:4] == [gestures[0]] * 4 and gestures[4] != gestures[0]  # one gesture per sheet range
    depth = ds.samples.column("depth_path").to_pylist()
    assert depth.count(None) == 1  # frame 6 of s01 has no depth file
    assert (out / "CARD.md").read_text().count("s01") >= 1 and "Table I" in (out / "CARD.md").read_text()
    assert "rgb_without_depth" in (out / "session_report.md").read_text()
    after = sorted((p.relative_to(sessions[0]), p.stat().st_mtime_ns) for p in sessions[0].rglob("*"))
    assert after == before  # nothing written into (or touched in) the session
    with pytest.raises(ValueError, match="class set"):
        build_dataset(sessions, tmp_path / "x", "3mhand")


def test_build_dualhands_splits_frames_one_to_one(tmp_path):
    s = write_session(tmp_path / "dual", 8, kind="dualhands", image_size=96)
    out = tmp_path / "dualhands"
    build_dataset([s], out, "dualhands", backend=_Oracle(s), backend_source="oracle")
    assert validate_dataset(out) == []
    splits = read_dataset(out).samples.column("split").to_pylist()
    assert splits.count("train") == splits.count("val") == 4


def test_a_failed_check_refuses_the_build_and_names_the_frame(sessions, tmp_path):
    class _Outside(_Oracle):
        def detect(self, frame):
            dets = super().detect(frame)
            if frame.index == 2:  # a 1-px box (one leaving the frame would be clipped to it)
                d = dets[0]
                dets[0] = HandDetection(np.r_[d.box[:2], d.box[:2] + 1.0], d.side, d.score, d.kp2d, d.kp3d_rel)
            return dets

    with pytest.raises(ChecksFailed, match="000002"):
        build_dataset(sessions[:1], tmp_path / "bad", "3mhand", classes="synth_presets",
                      backend=_Outside(sessions[0]), backend_source="oracle")
    assert not (tmp_path / "bad").exists()


def test_detection_and_gesture_experiments_train_on_a_built_3mhand_dataset(tmp_path):
    from handkit.cli.train import train
    from tests.conftest import compose_config

    sessions = [write_session(tmp_path / f"s0{k}", 8, kind="3mhand", image_size=96, subjects=(f"s0{k}",), seed=k)
                for k in (1, 2)]
    out = tmp_path / "3mhand"
    build_dataset(sessions, out, "3mhand", classes="synth_presets", backend=_Oracle(*sessions),
                  backend_source="oracle", val_subjects=["s02"], test_subjects=[])
    common = ["preset=cpu", "trainer.max_steps=2", "trainer.val_check_interval=2", "data.batch_size=4",
              "logger=csv", "test_after_fit=false", f"data.root={out}"]
    det = train(compose_config("train", ["experiment=det_fusion", "fusion=fusion3", "data=detection_folder",
                                         *common], output_dir=tmp_path / "det"))
    assert det["summary"]["global_step"] == 2 and "val" in det["metrics"]
    cls = train(compose_config("train", ["experiment=cls_handclasnet", "data=gestures_folder", "data.classes=synth_presets",
                                         "data.subject_split=null", *common], output_dir=tmp_path / "cls"))
    assert cls["summary"]["global_step"] == 2 and "accuracy" in cls["metrics"]["val"]


def test_build_cli_frames_only_and_with_mediapipe_proposals(sessions, tmp_path):
    from data_tools.cli import main
    from handkit.capture.backends.mediapipe_hands import mediapipe_available

    out = tmp_path / "frames_only"
    args = ["build-3mhand", *map(str, sessions), "--classes", "synth_presets", "--test-subjects", "s02"]
    assert main([*args, "--out", str(out)]) == 0
    assert validate_dataset(out) == [] and read_dataset(out).instances.num_rows == 0  # no backend: frames only
    assert main(["build-3mhand", str(sessions[0]), "--out", str(tmp_path / "y"), "--classes", "synth_presets",
                 "--pose", "p.ckpt"]) == 2  # --pose without --backend handkit: a usage error
    if not mediapipe_available():
        pytest.skip("the mediapipe extra is not installed")
    out = tmp_path / "mediapipe"
    assert main([*args, "--out", str(out), "--backend", "mediapipe"]) == 0
    assert validate_dataset(out) == []
    inst = read_dataset(out).instances.to_pylist()
    assert all(r["proposal_source"] == "mediapipe" and r["review_state"] == "proposed" for r in inst)


def test_build_with_the_handkit_backend_and_no_model_named_uses_the_shipped_models(sessions, tmp_path):
    from data_tools.cli import main

    out = tmp_path / "shipped"
    assert main(["build-3mhand", str(sessions[0]), "--out", str(out), "--classes", "synth_presets",
                 "--backend", "handkit"]) == 0
    assert validate_dataset(out) == []
    inst = read_dataset(out).instances.to_pylist()
    assert inst and {r["proposal_source"] for r in inst} == {"handkit:hand_detector.onnx"}
