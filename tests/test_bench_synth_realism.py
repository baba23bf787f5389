"""The synthetic-data realism meter (benchmarks/bench_synth_realism.py): the Wilson interval, the
palm-view test, matching and scoring on hand-made arrays (no MediaPipe), the renderer fallback,
and MediaPipe on two capsule crops plus a tiny end-to-end run (skipped without MediaPipe)."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

import benchmarks.bench_synth_realism as bench
from benchmarks.bench_synth_realism import (
    ImageResult,
    evaluate_image,
    fingers_up,
    match_image,
    palm_towards_camera,
    sample_renderer,
    score_images,
    wilson_interval,
)
from handkit.capture.types import HandDetection
from handkit.skeleton import NUM_HAND_JOINTS, WRIST


# ----------------------------------------------------------------------------- hand-made hands
def _palm_hand(side: str = "right", palm_to_camera: bool = True, z: float = 500.0) -> np.ndarray:
    """(21, 3) mm: a flat hand, fingers up (-y), 500 mm in front of the camera. A right hand seen
    palm-on has its index on the image right (+x) and its little finger on the left."""
    sign = 1.0 if side == "right" else -1.0
    if not palm_to_camera:
        sign = -sign  # seen from the back: the same hand, turned about the vertical axis
    j = np.zeros((NUM_HAND_JOINTS, 3))
    for f, x in zip((1, 5, 9, 13, 17), (40.0, 25.0, 8.0, -8.0, -25.0)):  # finger bases across the palm
        for k in range(4):
            j[f + k] = (sign * x, -60.0 - 20.0 * k - (15.0 if f > 1 else -30.0), 0.0)
    return j + (0.0, 0.0, z)


def _hand(kp2d, box, side="right", state=None, kp3d=None):
    kp2d = np.asarray(kp2d, np.float64)
    return SimpleNamespace(side=side, kp2d=kp2d, box=np.asarray(box, np.float64),
                           kp2d_state=np.full(NUM_HAND_JOINTS, 2) if state is None else np.asarray(state),
                           kp3d=_palm_hand(side) if kp3d is None else kp3d)


def _grid_hand(x0: float, y0: float, size: float = 100.0) -> np.ndarray:
    """21 points spread over a size x size box at (x0, y0), wrist at the bottom centre."""
    rng = np.random.default_rng(int(x0 + 7 * y0))
    kp = np.column_stack([x0 + rng.uniform(0, size, NUM_HAND_JOINTS), y0 + rng.uniform(0, size * 0.8, NUM_HAND_JOINTS)])
    kp[WRIST] = (x0 + size / 2, y0 + size)
    return kp


def _det(kp2d, side="right") -> HandDetection:
    kp2d = np.asarray(kp2d, np.float64)
    box = np.concatenate([kp2d.min(0), kp2d.max(0)])
    return HandDetection(box, side, 0.9, kp2d, np.zeros((NUM_HAND_JOINTS, 3)))


# ----------------------------------------------------------------------------- Wilson
def test_wilson_interval_known_values():
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.236593, 0.763407), abs=1e-6)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.277533), abs=1e-6)  # not empty at k = 0
    assert wilson_interval(10, 10) == pytest.approx((0.722467, 1.0), abs=1e-6)
    assert wilson_interval(95, 100) == pytest.approx((0.888250, 0.978456), abs=1e-6)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    for bad in ((3, 2), (-1, 5), (True, 5)):
        with pytest.raises(ValueError, match="wilson_interval"):
            wilson_interval(*bad)


# ----------------------------------------------------------------------------- view and direction
@pytest.mark.parametrize("side", ["left", "right"])
def test_palm_view_from_the_3d_joints(side):
    assert palm_towards_camera(_palm_hand(side, True), side)
    assert not palm_towards_camera(_palm_hand(side, False), side)
    # a left hand is the mirror image of a right one: the right hand's palm view is a left hand's back
    other = "left" if side == "right" else "right"
    assert not palm_towards_camera(_palm_hand(side, True), other)


def test_palm_view_uses_the_view_ray_not_the_optical_axis():
    # palm normal along +x (the hand turned 90 deg about the vertical axis), hand far to the camera's right
    right_palm = _palm_hand("right", True) - (0, 0, 500)
    turned = right_palm @ np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float).T  # (x, y, z) -> (z, y, -x)
    n_z = np.cross(turned[5] - turned[0], turned[17] - turned[0])
    assert abs(n_z[2]) < 1e-9 and n_z[0] != 0  # edge-on for the optical axis
    sign = np.sign(n_z[0])
    # seen from the side where the normal points back at the camera, the palm faces the camera
    assert palm_towards_camera(turned + (-sign * 400.0, 0, 500), "right")
    assert not palm_towards_camera(turned + (sign * 400.0, 0, 500), "right")


def test_fingers_up():
    kp = np.zeros((NUM_HAND_JOINTS, 2))
    kp[WRIST], kp[9] = (50, 90), (50, 40)
    assert fingers_up(kp)
    kp[9] = (50, 120)
    assert not fingers_up(kp)


# ----------------------------------------------------------------------------- matching and scoring
def test_match_a_crop_found_missed_and_false_positive():
    gt = _grid_hand(10, 10)
    hand = _hand(gt, (10, 10, 110, 110))
    res, fp = match_image([hand], [_det(gt + 2.0)])
    assert fp == 0 and res[0].det is not None and res[0].palm_view and res[0].side == "right"
    res, fp = match_image([hand], [])
    assert fp == 0 and res[0].det is None
    far = _grid_hand(300, 300)
    res, fp = match_image([hand], [_det(far)])
    assert fp == 1 and res[0].det is None  # a detection elsewhere: the hand is a miss and the detection a FP


def test_match_a_scene_by_side_and_overlap():
    left_gt, right_gt = _grid_hand(0, 0), _grid_hand(150, 0)
    hands = [_hand(left_gt, (0, 0, 100, 100), "left"), _hand(right_gt, (150, 0, 250, 100), "right")]
    dets = [_det(right_gt + 1, "right"), _det(left_gt - 1, "left"), _det(_grid_hand(400, 400), "left")]
    res, fp = match_image(hands, dets)
    assert res[0].det is dets[1] and res[1].det is dets[0] and fp == 1
    # the wrong side label still matches by overlap (counted by side accuracy, not as a miss)
    res, fp = match_image(hands, [_det(left_gt, "right")])
    assert res[0].det is not None and res[1].det is None and fp == 0


def test_score_images_rates_pck_epe_side_and_splits():
    box_side = 100.0  # PCK@0.2 threshold: 20 px
    hands_gt = [_grid_hand(0, 0), _grid_hand(0, 0), _grid_hand(0, 0), _grid_hand(0, 0)]
    box = (0, 0, box_side, box_side)
    state = np.full(NUM_HAND_JOINTS, 2)
    state[:5] = 1  # joints 0-4 occluded
    results = []
    # image 0: found, every joint 5 px off -> all correct; right side correct
    h, fp = match_image([_hand(hands_gt[0], box, "right", state)], [_det(hands_gt[0] + (3.0, 4.0), "right")])
    results.append(ImageResult(h, [h[0].det], fp, 0.01))
    # image 1: found with the wrong side; visible joints 10 px off, occluded ones 30 px off (wrong)
    pred = hands_gt[1] + (6.0, 8.0)
    pred[:5] = hands_gt[1][:5] + (18.0, 24.0)
    pred[WRIST] = hands_gt[1][WRIST] + (6.0, 8.0)  # keep the wrist close so the match holds
    h, fp = match_image([_hand(hands_gt[1], box, "right", state)], [_det(pred, "left")])
    results.append(ImageResult(h, [h[0].det], fp, 0.01))
    # image 2: missed, a back-view left hand, plus one false positive
    far = _det(_grid_hand(500, 500))
    h, fp = match_image([_hand(hands_gt[2], box, "left", state, kp3d=_palm_hand("left", False))], [far])
    results.append(ImageResult(h, [far], fp, 0.01))
    # image 3: missed, no detection
    h, fp = match_image([_hand(hands_gt[3], box, "left", state)], [])
    results.append(ImageResult(h, [], fp, 0.01))

    s = score_images(results)
    assert (s["images"], s["hands"], s["found"], s["detections"], s["false_positives"]) == (4, 4, 2, 3, 1)
    assert s["rate"] == 0.5 and s["wilson95"] == pytest.approx(list(wilson_interval(2, 4)))
    assert s["false_positives_per_image"] == 0.25
    assert s["pck_visible"] == 1.0  # visible joints: 5 and 10 px < 20 px
    # all 21: joints 1-4 of image 1 are 30 px off -> those joints score 1/2, the rest 1: mean (17 + 4 * 0.5) / 21
    assert s["pck_all21"] == pytest.approx((17 + 4 * 0.5) / 21)
    assert s["median_epe_visible_px"] == pytest.approx(7.5)  # 16 points at 5 px, 16 at 10 px
    assert s["visible_points"] == 32
    assert s["side_accuracy"] == 0.5 and s["side_correct"] == 1
    sp = s["splits"]
    assert (sp["side"]["right hands"]["found"], sp["side"]["right hands"]["hands"]) == (2, 2)
    assert (sp["side"]["left hands"]["found"], sp["side"]["left hands"]["hands"]) == (0, 2)
    assert sp["view"]["back to camera"]["hands"] == 1 and sp["view"]["palm to camera"]["hands"] == 3
    assert sum(v["hands"] for v in sp["pointing"].values()) == 4
    json.dumps(bench._json_safe(s), allow_nan=False)  # NaN-free once made JSON-safe


def test_score_images_with_nothing_found_is_nan_not_an_error():
    h, fp = match_image([_hand(_grid_hand(0, 0), (0, 0, 100, 100))], [])
    s = score_images([ImageResult(h, [], fp, 0.0)])
    assert s["rate"] == 0.0 and math.isnan(s["pck_visible"]) and math.isnan(s["side_accuracy"])
    assert bench._json_safe(s)["pck_visible"] is None


def test_pck_threshold_is_a_fifth_of_the_longer_box_side():
    gt = _grid_hand(0, 0)
    box = (0, 0, 100, 50)  # longer side 100 -> 20 px
    for off, want in ((19.9, 1.0), (20.1, 1 / 21)):  # past the threshold only the (exact) wrist is right
        pred = gt + (off, 0.0)
        pred[WRIST] = gt[WRIST]
        h, fp = match_image([_hand(gt, box)], [_det(pred)])
        s = score_images([ImageResult(h, [h[0].det], fp, 0.0)])
        assert s["pck_all21"] == pytest.approx(want)


# ----------------------------------------------------------------------------- renderer fallback
def test_renderer_fallback_is_announced(monkeypatch):
    def old(seed, index, kind="crops", image_size=256, split_fractions=(0.8, 0.1, 0.1), max_tilt_deg=None):
        return "test", ("old", kind, image_size)

    monkeypatch.setattr(bench, "render_sample", old)
    fn, note = sample_renderer("capsule")
    assert fn(1, 0, "crops", 64) == ("old", "crops", 64) and "no `renderer` argument" in note
    fn, note = sample_renderer("mesh")
    assert fn is None and "mesh skipped" in note

    def new(seed, index, kind="crops", image_size=256, split_fractions=(0.8, 0.1, 0.1), max_tilt_deg=None,
            renderer="capsule"):
        return "test", (renderer, kind, image_size)

    monkeypatch.setattr(bench, "render_sample", new)
    fn, note = sample_renderer("mesh")
    assert note is None and fn(1, 0, "scenes", 128) == ("mesh", "scenes", 128)


# ----------------------------------------------------------------------------- MediaPipe
def _need_mediapipe():
    from handkit.capture.backends.mediapipe_hands import INSTALL_HINT, mediapipe_available

    if not mediapipe_available():
        pytest.skip(f"MediaPipe is not installed: {INSTALL_HINT}")


def test_mediapipe_per_image_on_two_capsule_crops(tmp_path):
    _need_mediapipe()
    from handkit.data.synth import render_sample

    backend = bench.mediapipe_backend(max_num_hands=1)
    try:
        frames = [render_sample(1000, i, "crops", 256)[1] for i in (1, 4)]
        results = [evaluate_image(backend, f, i) for i, f in enumerate(frames)]
    finally:
        backend.close()
    for frame, res in zip(frames, results):
        assert len(res.hands) == 1 and len(res.detections) <= 1 and res.seconds > 0
        assert res.false_positives == len(res.detections) - (res.hands[0].det is not None)
        hand = res.hands[0]
        assert hand.side == frame.hands[0].side
        if hand.det is not None:  # found: side convention and pixel convention agree with the labels
            assert hand.det.kp2d.shape == (NUM_HAND_JOINTS, 2) and hand.det.side == hand.side
            side = float(np.max(hand.box[2:] - hand.box[:2]))
            err = np.linalg.norm(hand.det.kp2d - hand.kp2d, axis=1)
            assert np.median(err) < 0.2 * side
    s = score_images(results)
    assert s["hands"] == 2 and 0 <= s["found"] <= 2
    size = bench.write_sheet(tmp_path / "sheet.png", [("capsule", [("c256", [(f.rgb, r) for f, r in zip(frames, results)])]),
                                                     ("mesh", None)], rows=1, cols=2, tile=64)
    assert (tmp_path / "sheet.png").stat().st_size == size > 0


def test_benchmark_end_to_end_tiny(tmp_path, monkeypatch):
    _need_mediapipe()
    md, js, png = tmp_path / "r.md", tmp_path / "r.json", tmp_path / "s.png"
    bench.main(["--renderers", "capsule,mesh", "--n-crops", "2", "--n-scenes", "1", "--crop-sizes", "64",
                "--scene-size", "96", "--sheet-rows", "2", "--sheet-cols", "2", "--sheet-tile", "48",
                "--out-md", str(md), "--out-json", str(js), "--out-sheet", str(png)])
    out = json.loads(js.read_text())
    kinds = [(r["renderer"], r.get("kind"), r.get("size")) for r in out["rows"]]
    assert ("capsule", "crops", 64) in kinds and ("capsule", "scenes", 96) in kinds
    text = md.read_text()
    assert "--n-crops 2" in text and ">= 95 % of hands found" in text and "Machine:" in text
    if not bench.renderer_argument_supported():  # until the mesh renderer lands: a visible skip, not a crash
        assert any(r["renderer"] == "mesh" and "skipped" in r for r in out["rows"]) and "mesh skipped" in text
    assert png.stat().st_size > 0
