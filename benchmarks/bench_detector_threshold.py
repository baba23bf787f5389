"""The score threshold of a detector in the capture chain: precision, recall and F1 of its hand boxes
over score thresholds, on a split of a unified-format dataset, and the threshold with the best F1
(the value ``backends.handkit.score_threshold`` defaults to for the shipped detector).

Run: ``python benchmarks/bench_detector_threshold.py [--detector handkit/pretrained/hand_detector.onnx]
[--data data/synth_scenes_256_n4000_s0_mesh] [--split val] [--out reports/detector_threshold.md]``.

Protocol: every image of the split through :func:`handkit.capture.estimators.load_detector` (the
capture chain's letterbox and decoding, top 10 boxes, both sides as one class); a detection is a
true positive when it is the highest-scoring unmatched detection of IoU >= 0.5 with a labelled box
(greedy by score, one to one, as COCO matches); recall = matched labelled boxes / all labelled
boxes; precision = true positives / detections kept.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.*

from benchmarks.machine import machine_line
from handkit.boxes import box_iou
from handkit.capture.estimators import load_detector
from handkit.data.schema import read_dataset
from handkit.outputs import atomic_output_file
from handkit.pretrained import default_path
from handkit.reports.stamp import stamp_line

THRESHOLDS = np.round(np.arange(0.05, 0.76, 0.05), 2)
IOU = 0.5


def matched(scores: np.ndarray, boxes: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """True positives (N,) of detections sorted by score against the labelled boxes (greedy, one to one)."""
    tp = np.zeros(len(scores), bool)
    free = np.ones(len(truth), bool)
    iou = box_iou(boxes, truth) if len(truth) and len(boxes) else np.zeros((len(boxes), len(truth)))
    for k in np.argsort(-scores):
        cand = np.where(free & (iou[k] >= IOU))[0]
        if len(cand):
            j = cand[np.argmax(iou[k, cand])]
            free[j], tp[k] = False, True
    return tp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--detector", default=default_path("detector"))
    ap.add_argument("--data", type=Path, default=Path("data/synth_scenes_256_n4000_s0_mesh"))
    ap.add_argument("--split", default="val")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "reports" / "detector_threshold.md")
    args = ap.parse_args()
    ds = read_dataset(args.data)
    samples = ds.samples.to_pylist()
    inst = ds.instances.to_pylist()
    boxes_of: dict[str, list] = {}
    for r in inst:
        boxes_of.setdefault(r["sample_id"], []).append(r["bbox_xyxy"])
    detector = load_detector(args.detector, score_threshold=0.0, top_k=10)
    scores, tps, n_truth = [], [], 0
    rows = [s for s in samples if s["split"] == args.split]
    for s in rows:
        rgb = cv2.cvtColor(cv2.imread(str(ds.resolve(s["image_path"]))), cv2.COLOR_BGR2RGB)
        boxes, sc, _ = detector.detect(rgb)
        truth = np.asarray(boxes_of.get(s["sample_id"], []), np.float64).reshape(-1, 4)
        n_truth += len(truth)
        scores.append(sc)
        tps.append(matched(sc, boxes, truth))
    scores, tps = np.concatenate(scores), np.concatenate(tps)
    lines = ["# Detector score threshold", "",
             (f"`{Path(args.detector).name}` on the `{args.split}` split of `{args.data}` ({len(rows)} images, "
              f"{n_truth} labelled hands): hand boxes of IoU >= {IOU} matched one to one by score, both sides as "
              "one class (module notes of `benchmarks/bench_detector_threshold.py`)."), "",
             "| score threshold | detections | precision | recall | F1 |", "| ---: | ---: | ---: | ---: | ---: |"]
    best = (-1.0, None)
    for t in THRESHOLDS:
        keep = scores >= t
        tp = int(tps[keep].sum())
        precision = tp / max(int(keep.sum()), 1)
        recall = tp / max(n_truth, 1)
        f1 = 2 * precision * recall / max(precision + recall, 1e-12)
        best = max(best, (f1, t))
        lines.append(f"| {t:.2f} | {int(keep.sum())} | {precision:.3f} | {recall:.3f} | {f1:.3f} |")
        print(lines[-1], flush=True)
    lines += ["", f"Best F1 {best[0]:.3f} at score threshold {best[1]:.2f}.", "", machine_line(), "", stamp_line(), ""]
    with atomic_output_file(args.out, "bench_detector_threshold") as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
