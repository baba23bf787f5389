"""Score a capture backend (e.g. the pretrained MediaPipe Hands) on a unified-format dataset split,
with the 3D protocols of :func:`handkit.metrics.pose3d.score_pose3d` and the 2D metrics of
:func:`handkit.metrics.pose2d.pose2d_metrics`: the library side of ``handkit-eval backend=...``.

A backend is a different method from the project's networks: it runs on the whole image with its
own detector (no ground-truth crop), so each ground-truth hand must first be found.

Which hands are scored: the split's hands with at least ``min_kp3d`` annotated 3D joints (the rule
of :class:`handkit.data.datamodule.Pose3DDataset`). The backend runs once per image that holds
such a hand (``reset()`` before each one where the backend has it, so every image is scored on
its own, whatever the order).

Matching (:func:`match_hands`), per image, one to one, greedy: a (ground truth, detection) pair is
admissible when their boxes overlap by IoU >= ``iou_gate``, or the detection's wrist lies within
``wrist_gate`` x the ground-truth box's longer side of the annotated ground-truth wrist. Admissible
pairs are taken in the order: compatible side first (equal sides, or either side ``unknown``),
then the larger box IoU, then the nearer wrist. Every ground-truth hand of the image competes
(also those not scored), so a detection of an unscored hand is never credited to a scored one.

Misses: a scored hand with no matched detection is a miss. The 3D and 2D metrics are over the
matched hands only; ``hands_total``, ``hands_matched``, ``hands_missed`` and ``detection_rate``
(= matched / total) always come with them, so a number never hides the hands the backend did not
find. Detections matched to no hand are counted (``extra_detections``), matches whose side label
differs from the annotation too (``side_mismatches``; scored all the same: the side is a label,
the joints are the hand's). A matched detection without a finite 3D (or 2D) estimate is counted
(``pred3d_nonfinite``) and left out of the 3D averages (the 2D metrics count it as wrong, as
:func:`pose2d_metrics` does).

3D alignment of the backend's millimetres: a backend gives ``kp3d_rel``, root(wrist)-relative mm in
camera axes, while the protocols' alignments take the networks' output, the pose relative to
``root_joint`` divided by the length of its own ``scale_bone`` (:func:`normalize_root_relative`).
``align_prediction(mode="root_scale")`` multiplies the prediction by the ground-truth bone length
and adds the ground-truth root, *without* normalising by the predicted bone, so raw mm would come
out about a bone length (~30x) too large. The backend's pose is therefore normalised the same way
first (its own root joint and scale bone): ``root_scale`` then puts it at the ground-truth root with
the ground-truth bone length, exactly as for a network (equivalent to ``root_ratio`` with that
bone); ``root_ratio``, ``procrustes`` and ``centroid_scale`` re-estimate the scale and give the same
numbers for mm or normalised input. ``alignment=none`` is refused: a root-relative pose cannot be
compared with camera-frame millimetres without a root.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from handkit.alignment import normalize_root_relative
from handkit.boxes import box_iou
from handkit.capture.sources import read_rgb
from handkit.capture.types import Frame, HandDetection
from handkit.checks import check_number
from handkit.data.schema import column_array, read_dataset
from handkit.metrics.pose2d import pose2d_metrics
from handkit.metrics.pose3d import score_pose3d
from handkit.skeleton import NUM_HAND_JOINTS, REFERENCE_BONES, ROOT_JOINTS, WRIST

#: Report labels of the backends' rows (a different method from the project's networks).
BACKEND_LABELS: dict[str, str] = {
    "mediapipe": "MediaPipe Hands (pretrained)",
    "handkit": "handkit capture chain (detector + 3DHandPoseNet)",
}
#: What each backend is, for the record.
BACKEND_NOTES: dict[str, str] = {
    "mediapipe": ("pretrained MediaPipe Hands (Google), trained on other data, with its own palm detector on the "
                  "full image; not one of the project's networks"),
    "handkit": "the project's detector + 3DHandPoseNet on the full image (its own detections, no ground-truth crop)",
}
MISS_POLICY = ("3D and 2D metrics are over the matched hands only; hands_missed / detection_rate count the "
               "scored hands with no matched detection (not in the averages)")


def _sides_compatible(gt: str, det: str) -> bool:
    return gt == det or "unknown" in (gt, det)


def match_hands(gt_boxes: np.ndarray, gt_sides: Sequence[str], gt_wrists: np.ndarray,
                detections: Sequence[HandDetection], iou_gate: float = 0.1,
                wrist_gate: float = 0.5) -> list[int | None]:
    """For each ground-truth hand of one image, the index of its matched detection, or None.

    gt_boxes (G, 4) xyxy px; gt_sides (G,) ``left`` / ``right`` / ``unknown``; gt_wrists (G, 2) px,
    NaN where the wrist is not annotated. Admissible pairs: IoU >= ``iou_gate`` or wrist distance
    <= ``wrist_gate`` x the ground-truth box's longer side. Greedy, one to one, in the order
    (compatible side first, larger IoU, nearer wrist).
    """
    gt_boxes = np.asarray(gt_boxes, np.float64).reshape(-1, 4)
    gt_wrists = np.asarray(gt_wrists, np.float64).reshape(-1, 2)
    if len(gt_sides) != len(gt_boxes) or len(gt_wrists) != len(gt_boxes):
        raise ValueError(f"gt_boxes {gt_boxes.shape}, gt_sides ({len(gt_sides)}) and gt_wrists {gt_wrists.shape} "
                         "must describe the same hands")
    pairs = []
    for g, (box, side, wrist) in enumerate(zip(gt_boxes, gt_sides, gt_wrists)):
        size = float(np.max(box[2:] - box[:2])) if np.isfinite(box).all() else float("nan")
        for d, det in enumerate(detections):
            iou = float(box_iou(box, det.box)[0, 0])
            dist = float(np.linalg.norm(det.kp2d[WRIST] - wrist)) / size if size > 0 else float("nan")
            near = bool(np.isfinite(dist) and dist <= wrist_gate)
            if (iou >= iou_gate and iou > 0) or near:
                pairs.append((not _sides_compatible(side, det.side), -iou, dist if np.isfinite(dist) else np.inf, g, d))
    match: list[int | None] = [None] * len(gt_boxes)
    used: set[int] = set()
    for *_, g, d in sorted(pairs):
        if match[g] is None and d not in used:
            match[g] = d
            used.add(d)
    return match


def backend_protocol(metric: Mapping[str, Any]) -> dict[str, Any]:
    """The protocol dict :func:`score_pose3d` takes, checked for a backend's root-relative mm."""
    protocol = dict(metric)
    if protocol.get("alignment") == "none":
        raise ValueError("protocol.alignment=none compares camera-frame millimetres; a capture backend gives a "
                         "root-relative pose, so choose root_scale, root_ratio, procrustes or centroid_scale")
    for key, table in (("root_joint", ROOT_JOINTS), ("scale_bone", REFERENCE_BONES)):
        if protocol.get(key) not in table:
            raise ValueError(f"protocol {key}={protocol.get(key)!r}: expected one of {sorted(table)}")
    return protocol


def normalised_prediction(kp3d_rel: np.ndarray, root_joint: str, scale_bone: str) -> np.ndarray:
    """(N, 21, 3) root-relative mm -> the networks' representation: relative to ``root_joint``,
    divided by the length of its own ``scale_bone`` (see the module notes on alignment)."""
    normed, _, _ = normalize_root_relative(np.asarray(kp3d_rel, np.float64), ROOT_JOINTS[root_joint],
                                           REFERENCE_BONES[scale_bone])
    return normed


def evaluate_backend(backend, root: str | Path, split: str, metric: Mapping[str, Any], min_kp3d: int = NUM_HAND_JOINTS,
                     iou_gate: float = 0.1, wrist_gate: float = 0.5, pck2d_thr: float = 0.2,
                     auc2d_norm_px: float = 30.0, auc2d_thresholds: int = 20,
                     max_images: int | None = None) -> dict[str, Any]:
    """Run ``backend`` over the images of ``split`` in the dataset at ``root`` and score it.

    metric: the 3D protocol (keys of :func:`score_pose3d`, as a Pose3DTask's ``task.metric``).
    Returns ``{"pose3d": score_pose3d's dict or None (no matched hand with a finite 3D estimate),
    "pose2d": pose2d_metrics' dict or None, "counts": {...}, "matching": {...}, "seconds_per_image"}``.
    See the module notes for the matching and how misses are counted.
    """
    protocol = backend_protocol(metric)
    check_number("min_kp3d", min_kp3d, 1, NUM_HAND_JOINTS, integer=True)
    check_number("iou_gate", iou_gate, 0.0, 1.0)
    check_number("wrist_gate", wrist_gate, 0.0, 10.0)
    if max_images is not None:
        check_number("max_images", max_images, 1, integer=True)
    ds = read_dataset(root)
    samples, inst = ds.samples, ds.instances
    sample_ids = samples.column("sample_id").to_pylist()
    splits = samples.column("split").to_pylist()
    image_paths = samples.column("image_path").to_pylist()
    inst_sample = inst.column("sample_id").to_pylist()
    kp3d_state = column_array(inst, "instances", "kp3d_state")
    kp2d_state = column_array(inst, "instances", "kp2d_state")
    kp3d = column_array(inst, "instances", "kp3d")
    kp2d = column_array(inst, "instances", "kp2d")
    boxes = column_array(inst, "instances", "bbox_xyxy")
    sides = inst.column("hand_side").to_pylist()
    scored = (kp3d_state > 0).sum(axis=1) >= min_kp3d

    hands_of: dict[str, list[int]] = {}
    for i, sid in enumerate(inst_sample):
        hands_of.setdefault(sid, []).append(i)
    rows = [r for r, (sid, s) in enumerate(zip(sample_ids, splits))
            if s == split and any(scored[i] for i in hands_of.get(sid, []))]
    if not rows:
        raise ValueError(f"{root}: no hands with >= {min_kp3d} annotated 3D joints in split {split!r}")
    if max_images is not None:
        rows = rows[:max_images]

    matched_gt, matched_det = [], []
    counts = {"images": len(rows), "images_with_detections": 0, "detections": 0, "hands_total": 0,
              "hands_matched": 0, "hands_missed": 0, "extra_detections": 0, "side_mismatches": 0,
              "pred3d_nonfinite": 0}
    seconds = 0.0
    for n, r in enumerate(rows):
        sid = sample_ids[r]
        frame = Frame(index=n, t=0.0, rgb=read_rgb(ds.resolve(image_paths[r]), n), name=str(image_paths[r]))
        if hasattr(backend, "reset"):
            backend.reset()
        t0 = time.perf_counter()
        dets = list(backend.detect(frame))
        seconds += time.perf_counter() - t0
        counts["detections"] += len(dets)
        counts["images_with_detections"] += bool(dets)
        hands = hands_of[sid]
        wrists = np.where((kp2d_state[hands, WRIST] > 0)[:, None], kp2d[hands, WRIST], np.nan)
        match = match_hands(boxes[hands], [sides[i] for i in hands], wrists, dets, iou_gate, wrist_gate)
        counts["extra_detections"] += len(dets) - sum(m is not None for m in match)
        for i, m in zip(hands, match):
            if not scored[i]:
                continue
            counts["hands_total"] += 1
            if m is None:
                counts["hands_missed"] += 1
                continue
            counts["hands_matched"] += 1
            counts["side_mismatches"] += not _sides_compatible(sides[i], dets[m].side)
            matched_gt.append(i)
            matched_det.append(dets[m])
    counts["detection_rate"] = counts["hands_matched"] / counts["hands_total"]

    pose3d = pose2d = None
    if matched_gt:
        idx = np.array(matched_gt)
        pred3d = np.stack([d.kp3d_rel for d in matched_det])
        ok3d = np.isfinite(pred3d).all(axis=(1, 2))
        counts["pred3d_nonfinite"] = int((~ok3d).sum())
        if ok3d.any():
            pred_norm = normalised_prediction(pred3d[ok3d], protocol["root_joint"], protocol["scale_bone"])
            vis3d = kp3d_state[idx[ok3d]] > 0
            pose3d = score_pose3d(pred_norm, kp3d[idx[ok3d]].astype(np.float64), vis3d, protocol)
        pred2d = np.stack([d.kp2d for d in matched_det])
        gt2d = kp2d[idx].astype(np.float64)
        vis2d = (kp2d_state[idx] > 0) & np.isfinite(gt2d).all(-1)
        if vis2d.any():
            pose2d = pose2d_metrics(pred2d, np.nan_to_num(gt2d), vis2d, boxes[idx].astype(np.float64),
                                    pck_thr=pck2d_thr, auc_norm_px=auc2d_norm_px, auc_thresholds=auc2d_thresholds)
    return {
        "pose3d": pose3d,
        "pose2d": pose2d,
        "counts": counts,
        "matching": {"iou_gate": float(iou_gate), "wrist_gate": float(wrist_gate), "min_kp3d": int(min_kp3d),
                     "order": "compatible side, then larger box IoU, then nearer wrist; greedy, one to one",
                     "misses": MISS_POLICY},
        "prediction": ("backend kp3d_rel (root-relative mm, camera axes) normalised by its own "
                       f"{protocol['root_joint']} root and {protocol['scale_bone']} bone, then aligned by the protocol"),
        "seconds_per_image": seconds / len(rows),
    }
