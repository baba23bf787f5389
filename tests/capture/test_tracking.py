"""HandTracker: one rule per test (see handkit.capture.tracking's module docstring)."""

from __future__ import annotations

import numpy as np
import pytest

from handkit.boxes import box_iou
from handkit.capture.tracking import TRACK_COUNTERS, HandTracker
from handkit.capture.types import HandDetection

LEFT_BOX = (100.0, 100.0, 200.0, 200.0)
RIGHT_BOX = (400.0, 100.0, 500.0, 200.0)


def det(side: str, box=LEFT_BOX, score: float = 0.9, shift: float = 0.0) -> HandDetection:
    b = np.array(box) + [shift, 0.0, shift, 0.0]
    return HandDetection(box=b, side=side, score=score, kp2d=np.zeros((21, 2)), kp3d_rel=np.zeros((21, 3)))


def sides(out):
    return [s for s, _ in out]


def run(tracker, frames, start=0):
    return [tracker.update(start + i, dets) for i, dets in enumerate(frames)]


def test_box_iou():
    a = np.array([[0.0, 0.0, 10.0, 10.0]])
    b = np.array([[5.0, 0.0, 15.0, 10.0], [20.0, 20.0, 30.0, 30.0], [0.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(box_iou(a, b), [[50 / 150, 0.0, 0.0]])


def test_confirmed_after_min_hits_consecutive_frames():
    tracker = HandTracker(min_hits=3)
    outs = run(tracker, [[det("left")]] * 4)
    assert [sides(o) for o in outs] == [[], [], ["left"], ["left"]]
    # A miss before confirmation restarts the count.
    tracker = HandTracker(min_hits=3)
    outs = run(tracker, [[det("right", RIGHT_BOX)]] * 2 + [[]] + [[det("right", RIGHT_BOX)]] * 3)
    assert [sides(o) for o in outs] == [[], [], [], [], [], ["right"]]
    assert tracker.counters()["right"]["frames_missed"] == 0  # misses count only for confirmed tracks
    outs = run(HandTracker(min_hits=1), [[det("left")]])
    assert sides(outs[0]) == ["left"]


def test_lost_hand_is_absent_then_reacquired():
    tracker = HandTracker(min_hits=2, max_misses=3)
    d = det("left")
    # Confirmed; a 2-frame gap (< max_misses): nothing output meanwhile, back at once.
    outs = run(tracker, [[d], [d], [], [], [d]])
    assert [sides(o) for o in outs] == [[], ["left"], [], [], ["left"]]
    assert outs[4][0][1] is d and tracker.lost == ()
    # A 3-frame gap loses it: min_hits frames again.
    outs = run(tracker, [[], [], [], [d], [d]], start=5)
    assert [sides(o) for o in outs] == [[], [], [], [], ["left"]]
    c = tracker.counters()["left"]
    assert c == {"frames_output": 3, "frames_missed": 5, "reacquisitions": 1, "swaps_corrected": 0}
    assert set(c) == set(TRACK_COUNTERS)


def test_lost_reports_the_side_once():
    tracker = HandTracker(min_hits=1, max_misses=2)
    run(tracker, [[det("left"), det("right", RIGHT_BOX)], [det("right", RIGHT_BOX)]])
    assert tracker.lost == ()
    tracker.update(2, [det("right", RIGHT_BOX)])
    assert tracker.lost == ("left",)
    tracker.update(3, [])
    assert tracker.lost == ()


def test_skipped_frame_indices_are_misses():
    tracker = HandTracker(min_hits=1, max_misses=3)
    tracker.update(0, [det("left")])
    assert sides(tracker.update(3, [det("left")])) == ["left"]  # 2 skipped frames: still tracked
    assert tracker.counters()["left"]["frames_missed"] == 2
    tracker2 = HandTracker(min_hits=2, max_misses=3)
    run(tracker2, [[det("left")]] * 2)
    assert tracker2.update(1_000_000, [det("left")]) == []  # lost during the gap: needs min_hits again
    assert tracker2.lost == ("left",) and tracker2.counters()["left"]["frames_missed"] == 3
    with pytest.raises(ValueError, match="does not follow"):
        tracker2.update(1_000_000, [])


def test_unknown_side_takes_the_overlapping_track():
    tracker = HandTracker(min_hits=1, iou_gate=0.1)
    run(tracker, [[det("left"), det("right", RIGHT_BOX)]])
    out = tracker.update(1, [det("unknown", shift=20.0), det("unknown", RIGHT_BOX, shift=-30.0)])
    assert sides(out) == ["left", "right"]
    assert all(d.side == s for s, d in out)  # the returned detection carries the track's side
    # Overlapping no track (or too little): dropped.
    assert tracker.update(2, [det("unknown", (250.0, 100.0, 350.0, 200.0))]) == []
    assert tracker.update(3, [det("unknown", shift=115.0)]) == []  # the track is at shift 20: IoU 5 / 195
    assert HandTracker(min_hits=1).update(0, [det("unknown")]) == []  # no track yet


def test_two_detections_on_one_side():
    # With a track: the one overlapping it, whatever the scores.
    tracker = HandTracker(min_hits=1)
    tracker.update(0, [det("left")])
    near, far = det("left", score=0.5, shift=10.0), det("left", score=0.99, shift=300.0)
    out = tracker.update(1, [far, near])
    assert len(out) == 1 and out[0][1] is near
    # Without a track (or overlapping none): the higher score.
    out = HandTracker(min_hits=1).update(0, [near, far])
    assert len(out) == 1 and out[0][1] is far
    # A labelled detection far from its own track is still that side's hand.
    tracker.update(2, [far])
    assert tracker.update(3, [det("left", shift=300.0)])[0][0] == "left"


def test_swap_protection():
    tracker = HandTracker(min_hits=1, swap_iou=0.5)
    run(tracker, [[det("right", RIGHT_BOX)]])
    # The right hand's label flips for a frame: it stays the right track.
    out = tracker.update(1, [det("left", RIGHT_BOX, shift=5.0)])
    assert sides(out) == ["right"] and out[0][1].side == "right"
    assert tracker.counters()["right"]["swaps_corrected"] == 1
    assert tracker.counters()["left"]["frames_output"] == 0
    # Weak overlap with the other side's track (IoU < swap_iou): the label stands.
    out = tracker.update(2, [det("left", RIGHT_BOX, shift=60.0)])
    assert sides(out) == ["left"]


def test_swap_protection_with_both_hands():
    tracker = HandTracker(min_hits=1)
    run(tracker, [[det("left"), det("right", RIGHT_BOX)]])
    # Both labels flip: both corrected.
    out = tracker.update(1, [det("right", LEFT_BOX), det("left", RIGHT_BOX)])
    assert [(s, tuple(d.box)) for s, d in out] == [("left", LEFT_BOX), ("right", RIGHT_BOX)]
    assert tracker.counters()["left"]["swaps_corrected"] == tracker.counters()["right"]["swaps_corrected"] == 1
    # One flips, the other keeps its label: the flipped one is moved, no conflict.
    out = tracker.update(2, [det("left", LEFT_BOX), det("left", RIGHT_BOX)])
    assert [(s, tuple(d.box)) for s, d in out] == [("left", LEFT_BOX), ("right", RIGHT_BOX)]


def test_crossing_hands_keep_correct_labels():
    """Hands overlapping each other, correctly labelled: the right hand's box overlaps the left track
    more than its own, but the left label is held by a detection closer to the left track."""
    tracker = HandTracker(min_hits=1)
    left_box, right_box = (100.0, 100.0, 200.0, 200.0), (130.0, 100.0, 230.0, 200.0)
    run(tracker, [[det("left", left_box), det("right", right_box)]])
    left_now, right_now = det("left", left_box, shift=5.0), det("right", right_box, shift=-25.0)
    out = tracker.update(1, [left_now, right_now])
    assert [(s, d) for s, d in out] == [("left", left_now), ("right", right_now)]
    assert tracker.counters()["left"]["swaps_corrected"] == tracker.counters()["right"]["swaps_corrected"] == 0


def test_non_finite_box_overlaps_nothing():
    tracker = HandTracker(min_hits=1)
    tracker.update(0, [det("left")])
    assert tracker.update(1, [det("unknown", (np.nan, 0.0, 1.0, 1.0))]) == []


@pytest.mark.parametrize("kwargs, name", [({"iou_gate": 0.0}, "iou_gate"), ({"swap_iou": 1.5}, "swap_iou"),
                                          ({"min_hits": 0}, "min_hits"), ({"max_misses": 2.5}, "max_misses"),
                                          ({"iou_gate": float("nan")}, "iou_gate")])
def test_bounds(kwargs, name):
    with pytest.raises(ValueError, match=name):
        HandTracker(**kwargs)
