"""The semantic teleop scenario (paper B Table II): the gesture pilot, rendering changing gestures,
classification of the rendered hands, and the per-segment gesture and posture scores."""

from __future__ import annotations

import numpy as np
import pytest

from handkit.hand.gestures import PAPER_B_GESTURES
from handkit.teleop import closed_loop as CL
from handkit.teleop.mapping import MappingConfig
from handkit.teleop.pilots import gesture_pilot, gesture_schedule
from handkit.teleop.run import teleop
from tests.conftest import compose_config


def test_gesture_schedule_and_pilot():
    t = np.arange(10) / 4.0  # 0 .. 2.25 s
    assert gesture_schedule(["5", "C", "7"], 1.0, t) == ["5"] * 4 + ["C"] * 4 + ["7"] * 2
    assert gesture_schedule(["5", "C"], 0.5, t) == ["5", "5"] + ["C"] * 8  # the last one is held
    stream = gesture_pilot(["5", "C"], 0.5, MappingConfig(), fps=10.0)
    assert len(stream) == 10 and all(len(f) == 2 for f in stream)  # both arms' hands
    assert [f[0].gesture for f in stream] == ["5"] * 5 + ["C"] * 5
    np.testing.assert_allclose(stream[0][0].wrist, stream[-1][0].wrist)  # the hands hold still
    with pytest.raises(ValueError, match=r"unknown gestures \['Z'\]"):
        gesture_pilot(["5", "Z"], 0.5, MappingConfig())


class _Constant:
    """A stand-in classifier: always the same class probabilities (what classify_sequence needs)."""

    classes = PAPER_B_GESTURES
    source = "stub.ckpt"
    inference = "fp32"

    def __init__(self, label: str):
        self.p = np.full(len(self.classes), 0.1 / (len(self.classes) - 1))
        self.p[self.classes.index(label)] = 0.9
        self.calls = []

    def classify(self, rgb, depth, boxes):
        self.calls.append((rgb.shape, None if depth is None else depth.shape, np.asarray(boxes).shape))
        return np.tile(self.p, (len(boxes), 1))


def test_rendered_gestures_are_classified_into_records():
    truth = gesture_pilot(["5", "C"], 0.1, MappingConfig(), fps=10.0)  # 2 frames
    seq = CL.render_sequence(truth, None, image_size=96, seed=0)
    assert not np.array_equal(seq.rgb[0], seq.rgb[1])  # the gesture changed the image
    stream, summary = CL.classify_sequence(seq, _Constant("C"))
    assert [r.gesture for f in stream for r in f] == ["C"] * 4 and stream[0][0].gesture_prob == pytest.approx(0.9)
    assert summary["gesture_accuracy"] == 0.5 and summary["hands_missed"] == 0
    np.testing.assert_array_equal(stream[0][0].kp3d, truth[0][0].kp3d)  # only the gesture is perceived
    with pytest.raises(ValueError, match="unknown gestures"):
        CL.render_sequence(truth, "Q")


def test_scripted_gesture_scenario_scores_every_segment(tmp_path):
    cfg = compose_config("teleop", ["scenario=gestures", "mapping.mode=semantic", "scenario.segment_s=0.8",
                                    f"hydra.run.dir={tmp_path / 'run'}"], output_dir=tmp_path / "run")
    m = teleop(cfg)["metrics"]
    assert m["gesture_segments"] == 7 and m["gesture_accuracy"] == 1.0 and m["posture_cmd_err_rad"] == 0.0
    for g in PAPER_B_GESTURES:
        assert m[f"gesture/{g}/accuracy"] == 1.0 and m[f"gesture/{g}/posture_err_rad"] < 0.3
    assert m["counts/mapping_gesture_unknown"] == 0
    # the angle mode is refused: this scenario scores the semantic mapping
    cfg = compose_config("teleop", ["scenario=gestures"], output_dir=tmp_path / "angles")
    with pytest.raises(ValueError, match="mapping.mode=semantic"):
        teleop(cfg)


def test_wrong_gestures_show_in_the_posture_error(tmp_path, monkeypatch):
    """A classifier stuck on "5" (relax): only the "5" segment is right, and every other segment's
    commanded posture is off by the distance between relax and its own posture."""
    monkeypatch.setattr("handkit.capture.classifier.load_classifier", lambda path, *settings: _Constant("5"))
    cfg = compose_config("teleop", ["scenario=gestures", "mapping.mode=semantic", "scenario.segment_s=0.8",
                                    "pilot=closed_loop", "pilot.classifier=stub.ckpt", "pilot.image_size=96"],
                         output_dir=tmp_path / "run")
    record = teleop(cfg)
    m = record["metrics"]
    assert m["gesture/5/accuracy"] == 1.0 and m["gesture/5/posture_cmd_err_rad"] == 0.0
    assert all(m[f"gesture/{g}/accuracy"] == 0.0 and m[f"gesture/{g}/posture_cmd_err_rad"] > 0.05
               for g in PAPER_B_GESTURES[1:])
    assert m["gesture_accuracy"] == pytest.approx(1 / 7, abs=0.02)
    assert m["perception/gesture_accuracy"] == pytest.approx(m["gesture_accuracy"], abs=0.02)
    assert record["perception"] == "gestures classified"
