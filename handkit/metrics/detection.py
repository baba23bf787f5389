"""Hand detection metrics: COCO AP through torchmetrics + faster_coco_eval, per side, VOC AP@0.5.

:class:`DetectionEvaluator` takes one image at a time in original image px and reports (SPEC §2,
paper A Table 2, DATASETS.md "EgoHands / Oxford detection"):

- ``hand_ap`` / ``hand_ap50`` / ``hand_ap75``: side-agnostic COCO AP@[.50:.95], AP@.5, AP@.75
  (101-point interpolation, up to 100 detections per image), every hand one class;
- ``left_ap`` / ``left_ap50`` / ``right_ap`` / ``right_ap50``: COCO AP per side, a detection
  belonging to the side it predicts (detections of unknown side take part in the hand AP only);
  ground-truth hands of unknown side are ignore regions of both sides, so a detection on them is
  neither a true nor a false positive there;
- ``hand_voc_ap50``: PASCAL VOC AP at IoU >= 0.5 with all-point interpolation and VOC's
  "difficult" rule (:func:`voc_detection_ap`), what the EgoHands and Oxford papers report;
- ``num_images``, ``num_gt``, ``num_gt_ignored``; ``protocol`` names the protocol variant so that
  reports never mix numbers of different protocols.

Ignored ground truth (the ``gt_ignore`` flags, e.g. ``instances.is_difficult``, and under the
``oxford`` protocol every hand of axis-aligned box area <= 1500 px², Mittal et al. 2011 counting
only hands "bigger" than 1500 px²) goes to the COCO evaluator as ``iscrowd=1``: COCO matches each
detection first to the normal ground truth and only then to crowd regions, with the crowd overlap
``area(det ∩ gt) / area(det)``; a detection matched to a crowd region is dropped (neither TP nor
FP), a crowd region may absorb several detections, and crowd hands never count as misses. The VOC
AP uses VOC's own rule instead: standard IoU, and a detection whose best-overlap hand is difficult
is dropped.
"""

from __future__ import annotations

import contextlib
import logging

import numpy as np
import torch
from torchmetrics.detection import MeanAveragePrecision

from handkit.boxes import box_iou

PROTOCOLS = ("coco", "oxford")
OXFORD_SMALL_HAND_AREA = 1500.0  # px², Mittal et al. 2011: hands up to this area are not evaluated

COCO_IOU_THRESHOLDS: tuple[float, ...] = tuple(
    np.linspace(0.5, 0.95, int(np.round((0.95 - 0.5) / 0.05)) + 1, endpoint=True).tolist()
)
"""COCO IoU thresholds .50:.05:.95 in float64, built exactly as pycocotools' ``Params`` builds them: torchmetrics'
default (float32 ``torch.linspace``) moves e.g. 0.55 up to 0.55000001, so an IoU of exactly 0.55 (integer boxes)
would not match there and AP would differ from pycocotools' ``COCOeval``. Index 0 is exactly 0.5, index 5 exactly
0.75 (the AP50 / AP75 look-ups compare with ``==``)."""

COCO_REC_THRESHOLDS: tuple[float, ...] = tuple(
    np.linspace(0.0, 1.00, int(np.round((1.00 - 0.0) / 0.01)) + 1, endpoint=True).tolist()
)
"""COCO's 101 recall thresholds 0:.01:1 in float64, built exactly as pycocotools' ``Params`` builds them: with
torchmetrics' float32 default a recall landing exactly on a threshold (e.g. 7 of 100 or 20 hands found) is counted
differently from pycocotools' ``COCOeval``."""


def voc_ap_all_point(recall: np.ndarray, precision: np.ndarray) -> float:
    """PASCAL VOC (2010 onwards) all-point interpolated AP: the area under the precision-recall
    curve after making precision monotonically non-increasing, ``Σ (r_i - r_{i-1}) max_{j>=i} p_j``.

    recall, precision: (D,) cumulative values over detections sorted by descending score.
    """
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[0.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]
    steps = np.flatnonzero(r[1:] != r[:-1])
    return float(np.sum((r[steps + 1] - r[steps]) * p[steps + 1]))


def voc_detection_ap(
    images: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], iou_threshold: float = 0.5
) -> float:
    """VOC detection AP of one class over images of ``(pred_boxes (N, 4), scores (N,), gt_boxes
    (M, 4), gt_difficult (M,) bool)`` in px.

    VOC matching (devkit VOCevaldet): detections in descending score order (stable); each takes the
    ground-truth box of highest IoU in its image; IoU >= threshold: difficult -> ignored, first
    match -> TP, already matched -> FP; else FP. Recall is over the non-difficult boxes. Boxes are
    continuous px (no VOC "+1" pixel). NaN when there is no non-difficult box.
    """
    num_pos = sum(int((~d).sum()) for _, _, _, d in images)
    if num_pos == 0:
        return float("nan")
    scores = np.concatenate([s for _, s, _, _ in images])
    image_of = np.concatenate([np.full(len(s), k) for k, (_, s, _, _) in enumerate(images)])
    det_of = np.concatenate([np.arange(len(s)) for _, s, _, _ in images])
    ious = [box_iou(p, g) for p, _, g, _ in images]
    matched = [np.zeros(len(g), bool) for _, _, g, _ in images]
    tp = np.zeros(len(scores))
    fp = np.zeros(len(scores))
    for k, order in enumerate(np.argsort(-scores, kind="stable")):
        img, det = image_of[order], det_of[order]
        iou = ious[img][det]
        if iou.size == 0 or iou.max() < iou_threshold:
            fp[k] = 1
            continue
        j = int(np.argmax(iou))
        if images[img][3][j]:
            continue
        if matched[img][j]:
            fp[k] = 1
        else:
            tp[k] = 1
            matched[img][j] = True
    tp, fp = np.cumsum(tp), np.cumsum(fp)
    precision = tp / np.maximum(tp + fp, np.finfo(np.float64).eps)
    return voc_ap_all_point(tp / num_pos, precision)


def _as_array(x, name: str, shape_tail: tuple[int, ...], dtype) -> np.ndarray:
    a = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
    a = a.astype(dtype).reshape((-1, *shape_tail)) if a.size == 0 else a.astype(dtype)
    if a.shape[1:] != shape_tail or a.ndim != 1 + len(shape_tail):
        raise ValueError(
            f"detection update: {name} must have shape (N, {', '.join(map(str, shape_tail))}), got {a.shape}"
        )
    return a


def _coco_metric(
    class_metrics: bool = False, iou_thresholds: tuple[float, ...] = COCO_IOU_THRESHOLDS
) -> MeanAveragePrecision:
    """The one place a COCO AP evaluator is built: always with pycocotools' float64 IoU and recall thresholds
    (torchmetrics takes them as lists of python floats and hands them to faster_coco_eval's ``params`` as float64
    arrays unchanged)."""
    return MeanAveragePrecision(
        box_format="xyxy",
        iou_type="bbox",
        backend="faster_coco_eval",
        iou_thresholds=list(iou_thresholds),
        rec_thresholds=list(COCO_REC_THRESHOLDS),
        class_metrics=class_metrics,
    )


def _per_class(result: dict, key: str = "map_per_class") -> dict[int, float]:
    classes = torch.atleast_1d(result["classes"]).tolist()
    values = torch.atleast_1d(result[key]).tolist()
    return {int(c): (float("nan") if v < 0 else float(v)) for c, v in zip(classes, values)}


@contextlib.contextmanager
def _quiet_evaluator():
    """Silence faster_coco_eval's per-call INFO summary tables (the numbers are returned instead)."""
    logger = logging.getLogger("faster_coco_eval")
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


class DetectionEvaluator:
    """Accumulates per-image detections and ground truth; :meth:`compute` gives the metrics dict
    of the module docstring. ``protocol``: "coco" (only ``gt_ignore`` hands ignored) or "oxford"
    (also every hand of box area <= ``small_hand_area`` px²)."""

    def __init__(self, protocol: str = "coco", small_hand_area: float = OXFORD_SMALL_HAND_AREA):
        if protocol not in PROTOCOLS:
            raise ValueError(f"detection protocol must be one of {PROTOCOLS}, got {protocol!r}")
        self.protocol = protocol
        self.small_hand_area = small_hand_area
        self.reset()

    @property
    def protocol_name(self) -> str:
        if self.protocol == "oxford":
            return f"oxford_gt_area>{self.small_hand_area:g}px2"
        return "coco"

    def reset(self) -> None:
        self._hand = _coco_metric()
        self._sides = _coco_metric(class_metrics=True)
        self._sides50 = _coco_metric(class_metrics=True, iou_thresholds=COCO_IOU_THRESHOLDS[:1])  # 0.5 only
        self._voc: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._num_gt = 0
        self._num_ignored = 0

    def update(self, pred_boxes, scores, pred_sides, gt_boxes, gt_sides, gt_ignore=None) -> None:
        """One image, original px: pred_boxes (N, 4) xyxy, scores (N,), pred_sides (N,) 0 left /
        1 right / -1 unknown; gt_boxes (M, 4) xyxy, gt_sides (M,) same codes; gt_ignore (M,) bool
        hands excluded from AP (None: none)."""
        pb = _as_array(pred_boxes, "pred_boxes", (4,), np.float64)
        sc = _as_array(scores, "scores", (), np.float64)
        ps = _as_array(pred_sides, "pred_sides", (), np.int64)
        gb = _as_array(gt_boxes, "gt_boxes", (4,), np.float64)
        gs = _as_array(gt_sides, "gt_sides", (), np.int64)
        ign = np.zeros(len(gb), bool) if gt_ignore is None else _as_array(gt_ignore, "gt_ignore", (), bool)
        if not len(pb) == len(sc) == len(ps):
            raise ValueError(
                f"detection update: pred_boxes {len(pb)}, scores {len(sc)}, pred_sides {len(ps)} differ in length"
            )
        if not len(gb) == len(gs) == len(ign):
            raise ValueError(
                f"detection update: gt_boxes {len(gb)}, gt_sides {len(gs)}, gt_ignore {len(ign)} differ in length"
            )
        for name, s in (("pred_sides", ps), ("gt_sides", gs)):
            if not np.isin(s, (-1, 0, 1)).all():
                raise ValueError(
                    f"detection update: {name} must be 0 left, 1 right or -1 unknown, got {np.unique(s)}"
                )
        if self.protocol == "oxford":
            ign = ign | ((gb[:, 2:] - gb[:, :2]).prod(axis=1) <= self.small_hand_area)
        self._num_gt += len(gb)
        self._num_ignored += int(ign.sum())
        self._voc.append((pb, sc, gb, ign))

        # float64 boxes and scores, as pycocotools sees them: float32 would merge scores closer than 6e-8
        # (a different ranking) and shift non-integer box edges
        def t(a, dtype=torch.float64):
            return torch.as_tensor(a, dtype=dtype)

        self._hand.update(
            [{"boxes": t(pb), "scores": t(sc), "labels": t(np.zeros(len(pb)), torch.long)}],
            [{"boxes": t(gb), "labels": t(np.zeros(len(gb)), torch.long), "iscrowd": t(ign, torch.long)}],
        )
        # per side: unknown-side ground truth becomes a crowd region of both sides
        known = ps >= 0
        unknown = gs < 0
        side_gt_boxes = np.concatenate([gb[~unknown], gb[unknown], gb[unknown]])
        side_gt_labels = np.concatenate([gs[~unknown], np.zeros(unknown.sum()), np.ones(unknown.sum())])
        side_gt_crowd = np.concatenate([ign[~unknown], np.ones(2 * unknown.sum(), bool)])
        preds = [{"boxes": t(pb[known]), "scores": t(sc[known]), "labels": t(ps[known], torch.long)}]
        target = [
            {
                "boxes": t(side_gt_boxes),
                "labels": t(side_gt_labels, torch.long),
                "iscrowd": t(side_gt_crowd, torch.long),
            }
        ]
        self._sides.update(preds, target)
        self._sides50.update(preds, target)

    def compute(self) -> dict[str, float | str]:
        """Flat metrics dict (module docstring); AP is NaN where a class has no counted hand."""
        if not self._voc:
            raise ValueError("detection compute: no images were added with update()")
        with _quiet_evaluator():
            hand = self._hand.compute()
            sides = _per_class(self._sides.compute())
            sides50 = _per_class(self._sides50.compute())

        def ap(v: torch.Tensor) -> float:
            return float("nan") if float(v) < 0 else float(v)

        nan = float("nan")
        return {
            "protocol": self.protocol_name,
            "hand_ap": ap(hand["map"]),
            "hand_ap50": ap(hand["map_50"]),
            "hand_ap75": ap(hand["map_75"]),
            "left_ap": sides.get(0, nan),
            "left_ap50": sides50.get(0, nan),
            "right_ap": sides.get(1, nan),
            "right_ap50": sides50.get(1, nan),
            "hand_voc_ap50": voc_detection_ap(self._voc, 0.5),
            "num_images": float(len(self._voc)),
            "num_gt": float(self._num_gt),
            "num_gt_ignored": float(self._num_ignored),
        }
