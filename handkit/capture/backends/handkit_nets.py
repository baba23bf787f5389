"""The ``handkit`` capture backend: the project's trained networks, frame -> detector -> crop ->
3DHandPoseNet (-> HandClasNet gesture, when a classifier is given)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handkit.capture.backends._registry import register_backend
from handkit.capture.types import Frame, HandDetection
from handkit.skeleton import NUM_HAND_JOINTS

_SIDE_NAMES = {0: "left", 1: "right", -1: "unknown"}


@register_backend("handkit")
class HandkitNets:
    """Detector + 3D pose (+ gesture) from handkit training runs.

    detector: a detection checkpoint (``.ckpt``; DuHandLocNet gives sides from the body, a
    two-class CenterNet / HandDetNet from its classes, a one-class one gives ``unknown``) or its
    ``handkit-export`` ONNX file (run by ONNX Runtime); its input is made with the RGB-D fusion it
    was trained with (``data.fusion`` of its run, or the ONNX metadata), so a fused detector needs a
    source with depth. pose: a 3DHandPoseNet checkpoint, or null for boxes, sides and scores only
    (keypoints NaN: detector-only proposals for dataset building).
    classifier: a HandClasNet checkpoint (``.ckpt``) or its ``handkit-export`` ONNX file, or null;
    each hand then gets its most probable ``gesture`` and that ``gesture_prob``, from the frame's
    RGB and, when the source has it, depth (a depth-stream classifier needs it). score_threshold:
    detections kept. max_hands: at most this many, best first. precision (``fp32`` | ``bf16`` |
    ``auto``) and channels_last: the torch networks' execution path (:mod:`handkit.inference`; bf16
    weights + channels_last is the fastest measured on a CPU with native bf16, ONNX Runtime for
    small networks: reports/perf.md). bone_mm: the pilot's reference-bone length in mm (null: the
    hand model's).

    The hands of a frame are cropped and posed (and classified) as one batch.
    """

    def __init__(self, detector: str, pose: str | None = None, classifier: str | None = None, score_threshold: float = 0.3,
                 max_hands: int = 2, precision: str = "fp32", channels_last: bool = False,
                 bone_mm: float | None = None):
        from handkit.capture.estimators import load_detector, load_estimator  # torch only for a .ckpt
        from handkit.inference import inference_path

        execution = inference_path(precision, channels_last, "backends.handkit")
        self.detector = load_detector(detector, score_threshold, max(10, max_hands), execution.precision,
                                      execution.channels_last)
        self.pose = None if pose is None else load_estimator(pose, execution.precision,
                                                             channels_last=execution.channels_last)
        self.classifier = None
        if classifier is not None:  # its own choice for auto (load_classifier)
            from handkit.capture.classifier import load_classifier

            self.classifier = load_classifier(classifier, precision, channels_last, what="backend.classifier")
        self.max_hands = max_hands
        self.bone_mm = bone_mm
        self.name = (f"handkit detector={Path(detector).name}"
                     + (f" pose={Path(pose).name}" if pose is not None else "")
                     + (f" classifier={Path(classifier).name}" if classifier is not None else "")
                     + f" inference={execution}")

    def detect(self, frame: Frame) -> list[HandDetection]:
        if self.classifier is not None:
            self.classifier.check_frame(frame)  # at the first frame, hands or not
        boxes, scores, sides = self.detector.detect(frame.rgb, frame.depth)
        order = np.argsort(-scores)[: self.max_hands]
        boxes, scores, sides = boxes[order], scores[order], [_SIDE_NAMES[int(s)] for s in sides[order]]
        if not len(boxes):
            return []
        if self.pose is not None:
            kp3d_rel, kp2d = self.pose.estimate(frame.rgb, boxes, sides, self.bone_mm)
        else:
            kp3d_rel, kp2d = np.full((len(boxes), NUM_HAND_JOINTS, 3), np.nan), np.full((len(boxes), NUM_HAND_JOINTS, 2), np.nan)
        gestures = self.classifier.label(frame, boxes) if self.classifier is not None else [(None, None)] * len(boxes)
        return [HandDetection(b, s, float(p), uv, rel, g, gp)
                for b, s, p, uv, rel, (g, gp) in zip(boxes, sides, scores, kp2d, kp3d_rel, gestures)]
