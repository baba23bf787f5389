"""One track per hand side ("left" / "right") across frames: which detections of a frame are output.

:meth:`HandTracker.update` applies, per frame, in this order:

1. **Frames.** Frame indices must increase; indices skipped since the last call are frames
   without any detection (rule 4).
2. **Side of each detection**, decided for all of them at once from their own labels, with the
   IoU of each box against each live track's last box:

   - ``unknown``: the side of the track it overlaps most, if that IoU >= ``iou_gate``; else dropped.
   - labelled S, swap protection: moved to the other side O (counted in O's ``swaps_corrected``)
     when its IoU with O's track is >= ``swap_iou``, larger than its IoU with S's track (0 without
     one), and larger than that of every detection labelled O in the frame with O's track. So a
     hand whose label flips keeps its track, while two correctly labelled hands that cross (each
     label held by the detection on its own track) are left alone.
3. **One hand per side.** Of the detections given a side, the one overlapping that side's track
   most if that IoU >= ``iou_gate``, else the highest score; the others are dropped. A labelled
   detection needs no overlap with its side's track: the label is the identity.
4. **Tracks.** A side's detection extends its track or starts one. A track is *confirmed* once it
   had a detection in ``min_hits`` consecutive frames; the detection of a confirmed track is
   output, with ``side`` set to the track's side. A frame without a detection for a side outputs
   nothing for it (a lost hand is absent, never a stale value): a track not yet confirmed is
   deleted; a confirmed one counts the miss (``frames_missed``) and is deleted, *lost*, at its
   ``max_misses``-th consecutive miss, after which the side needs ``min_hits`` frames again
   (``reacquisitions`` counts such re-confirmations). Before that it is output again as soon as
   its hand is back.

Boxes are compared as last seen (no motion model).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from handkit.boxes import box_iou
from handkit.capture.records import RECORD_SIDES
from handkit.capture.types import HandDetection

#: Per-side counters of :meth:`HandTracker.counters`.
TRACK_COUNTERS = ("frames_output", "frames_missed", "reacquisitions", "swaps_corrected")


@dataclasses.dataclass
class _Track:
    box: np.ndarray  # (4,) xyxy px of the last detection
    hits: int = 0  # frames with a detection since the track started (consecutive while unconfirmed)
    misses: int = 0  # consecutive frames without a detection
    confirmed: bool = False


class HandTracker:
    """At most one confirmed hand per side and frame (rules in the module docstring).

    iou_gate: least IoU in (0, 1] that ties an unknown-side detection, or one of several claiming a
    side, to a track; swap_iou: least IoU in (0, 1] with the other side's track that moves a
    detection there; min_hits: consecutive frames (>= 1) that confirm a track; max_misses:
    consecutive missed frames (>= 1) that lose a confirmed track. After each :meth:`update`,
    :attr:`lost` holds the sides whose confirmed track was lost in it (reset their filters).
    """

    def __init__(self, iou_gate: float = 0.1, min_hits: int = 3, max_misses: int = 5, swap_iou: float = 0.5):
        for name, value in (("iou_gate", iou_gate), ("swap_iou", swap_iou)):
            if not (np.isfinite(value) and 0 < value <= 1):
                raise ValueError(f"HandTracker.{name}: must be in (0, 1], got {value}")
        for name, value in (("min_hits", min_hits), ("max_misses", max_misses)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"HandTracker.{name}: must be an integer >= 1, got {value!r}")
        self.iou_gate, self.swap_iou = float(iou_gate), float(swap_iou)
        self.min_hits, self.max_misses = int(min_hits), int(max_misses)
        self._tracks: dict[str, _Track] = {}
        self._confirmed_before = dict.fromkeys(RECORD_SIDES, False)
        self._counters = {side: dict.fromkeys(TRACK_COUNTERS, 0) for side in RECORD_SIDES}
        self._frame: int | None = None
        self.lost: tuple[str, ...] = ()

    def counters(self) -> dict[str, dict[str, int]]:
        """``{side: {counter: n}}`` for the run summary (:data:`TRACK_COUNTERS`); ``swaps_corrected``
        counts the detections moved to that side."""
        return {side: dict(c) for side, c in self._counters.items()}

    def update(self, frame_index: int, detections: list[HandDetection]) -> list[tuple[str, HandDetection]]:
        """This frame's confirmed hands: ``[(side, detection)]``, at most one per side, left first."""
        if self._frame is not None and frame_index <= self._frame:
            raise ValueError(f"HandTracker.update: frame {frame_index} does not follow frame {self._frame}")
        lost: list[str] = []
        if self._frame is not None:
            # Skipped frames: every track is gone after max_misses of them.
            for _ in range(min(frame_index - self._frame - 1, self.max_misses)):
                self._step({}, lost)
        self._frame = frame_index
        out = self._step(self._assign(detections), lost)
        self.lost = tuple(lost)
        return out

    def _assign(self, detections: list[HandDetection]) -> dict[str, HandDetection]:
        """Rules 2 and 3: side -> the one detection given that side."""
        if not detections:
            return {}
        boxes = np.stack([d.box for d in detections])
        iou = np.zeros((len(detections), len(RECORD_SIDES)))  # column j: RECORD_SIDES[j]'s track
        for j, side in enumerate(RECORD_SIDES):
            if side in self._tracks:
                iou[:, j] = box_iou(boxes, self._tracks[side].box[None])[:, 0]
        iou = np.nan_to_num(iou, nan=0.0)  # a non-finite box overlaps nothing
        labels = [d.side for d in detections]
        claims: dict[str, list[int]] = {side: [] for side in RECORD_SIDES}
        for i, label in enumerate(labels):
            if label not in RECORD_SIDES:  # unknown
                j = int(np.argmax(iou[i]))
                if iou[i, j] >= self.iou_gate:
                    claims[RECORD_SIDES[j]].append(i)
                continue
            s = RECORD_SIDES.index(label)
            o = 1 - s
            rivals = [iou[k, o] for k, lab in enumerate(labels) if lab == RECORD_SIDES[o]]
            if iou[i, o] >= self.swap_iou and iou[i, o] > iou[i, s] and all(r < iou[i, o] for r in rivals):
                claims[RECORD_SIDES[o]].append(i)
                self._counters[RECORD_SIDES[o]]["swaps_corrected"] += 1
            else:
                claims[label].append(i)
        chosen = {}
        for j, side in enumerate(RECORD_SIDES):
            idx = claims[side]
            if not idx:
                continue
            best = max(idx, key=lambda i: iou[i, j])
            if iou[best, j] < self.iou_gate:
                best = max(idx, key=lambda i: detections[i].score)
            det = detections[best]
            chosen[side] = det if det.side == side else dataclasses.replace(det, side=side)
        return chosen

    def _step(self, chosen: dict[str, HandDetection], lost: list[str]) -> list[tuple[str, HandDetection]]:
        """Rule 4 for one frame; appends the sides lost in it to ``lost``."""
        out = []
        for side in RECORD_SIDES:
            track, det, counts = self._tracks.get(side), chosen.get(side), self._counters[side]
            if det is None:
                if track is None:
                    continue
                if not track.confirmed:
                    del self._tracks[side]
                    continue
                track.misses += 1
                counts["frames_missed"] += 1
                if track.misses >= self.max_misses:
                    del self._tracks[side]
                    lost.append(side)
                continue
            if track is None:
                track = self._tracks[side] = _Track(det.box)
            track.box, track.hits, track.misses = det.box, track.hits + 1, 0
            if not track.confirmed and track.hits >= self.min_hits:
                track.confirmed = True
                counts["reacquisitions"] += self._confirmed_before[side]
                self._confirmed_before[side] = True
            if track.confirmed:
                out.append((side, det))
                counts["frames_output"] += 1
        return out
