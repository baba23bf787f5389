"""The capture chain, frame by frame: source frame -> backend detections -> one track per side ->
absolute wrist (depth, or K + the hand's size) -> One Euro filter -> per-hand records.

:class:`CapturePipeline` is the library side of ``handkit-capture`` and of the teleop pilot
``pilot=capture``; :func:`run_capture` adds the outputs (record stream, annotated video, summary).
Units: px, mm (camera frame: x right, y down, z forward), s.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterable, Iterator, Mapping
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from handkit.capture.annotate import AnnotatedWriter, draw_frame
from handkit.capture.backends import CaptureBackend, create_backend
from handkit.capture.filters import HandFilter
from handkit.capture.records import RECORD_SIDES, HandRecord, RecordWriter, record_from_kp3d
from handkit.capture.sources import DatasetSource, ImageSource, open_source
from handkit.capture.tracking import HandTracker
from handkit.capture.types import Frame, HandDetection
from handkit.capture.wrist import absolute_wrist

TOOL = "handkit-capture"


def pinhole_intrinsics(width: int, height: int, fov_deg: float) -> np.ndarray:
    """(3, 3) K of a centred pinhole whose horizontal field of view is ``fov_deg``: the assumption
    for a source that does not know its intrinsics (a webcam, a video file)."""
    if not 1.0 <= fov_deg <= 170.0:
        raise ValueError(f"fov_deg must be in [1, 170], got {fov_deg!r}")
    f = (width / 2) / math.tan(math.radians(fov_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def intrinsics_of(intrinsics: Iterable[float] | None, fov_deg: float, width: int, height: int) -> np.ndarray:
    """K for frames without their own: ``intrinsics`` [fx, fy, cx, cy] px, else :func:`pinhole_intrinsics`."""
    if intrinsics is None:
        return pinhole_intrinsics(width, height, fov_deg)
    values = [float(v) for v in intrinsics]
    if len(values) != 4 or not all(math.isfinite(v) for v in values) or values[0] <= 0 or values[1] <= 0:
        raise ValueError(f"intrinsics must be [fx, fy, cx, cy] with fx, fy > 0, got {list(intrinsics)}")
    fx, fy, cx, cy = values
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


class CapturePipeline:
    """Frames -> per-hand records.

    backend: a :class:`~handkit.capture.backends.CaptureBackend`. tracker: a
    :class:`~handkit.capture.tracking.HandTracker` (one track per side; a hand is output once its
    track is confirmed, and never as a stale value when it is not seen). hand_filter: a
    :class:`~handkit.capture.filters.HandFilter` or None (reset for a side whose track was lost).
    intrinsics / fov_deg: K for frames without their own (:func:`intrinsics_of`). depth_window,
    depth_gap_mm: the depth wrist (:func:`handkit.capture.wrist.absolute_wrist`). fps / t0: the
    stream's nominal timing; a record's ``t`` is its frame's nominal time ``t0 + index / fps``.

    :meth:`process` returns one frame's records; ``stats`` counts frames, records per side, hands
    the backend found but the chain dropped (``unconfirmed``: the track was not confirmed yet,
    ``no_wrist``: no absolute wrist), and ``seconds`` per stage (``backend``, ``track``, ``wrist``,
    ``filter``).
    """

    def __init__(self, backend: CaptureBackend, tracker: HandTracker, hand_filter: HandFilter | None,
                 fps: float, t0: float = 0.0, intrinsics: Iterable[float] | None = None, fov_deg: float = 60.0,
                 depth_window: int = 5, depth_gap_mm: float = 100.0):
        self.backend, self.tracker, self.hand_filter = backend, tracker, hand_filter
        self.fps, self.t0 = float(fps), float(t0)
        self.intrinsics, self.fov_deg = intrinsics, fov_deg
        self.depth_window, self.depth_gap_mm = depth_window, depth_gap_mm
        self._K: dict[tuple[int, int], np.ndarray] = {}
        self.stats: dict[str, Any] = {
            "frames": 0, "frames_with_hands": 0, "records": {s: 0 for s in RECORD_SIDES},
            "detections": 0, "unconfirmed": 0, "no_wrist": 0, "wrist_sources": {},
            "seconds": {"backend": 0.0, "track": 0.0, "wrist": 0.0, "filter": 0.0},
        }

    def default_K(self, frame: Frame) -> np.ndarray:
        h, w = frame.rgb.shape[:2]
        if (w, h) not in self._K:
            self._K[(w, h)] = intrinsics_of(self.intrinsics, self.fov_deg, w, h)
        return self._K[(w, h)]

    def process(self, frame: Frame) -> tuple[list[HandRecord], list[tuple[str, HandDetection]]]:
        """One frame -> (its records, the (side, detection) pairs they came from)."""
        sec = self.stats["seconds"]
        start = time.perf_counter()
        detections = self.backend.detect(frame)
        tracked = time.perf_counter()
        sec["backend"] += tracked - start
        confirmed = self.tracker.update(frame.index, detections)
        for side in self.tracker.lost:
            if self.hand_filter is not None:
                self.hand_filter.reset(side)
        now = time.perf_counter()
        sec["track"] += now - tracked
        t = self.t0 + frame.index / self.fps
        records, used = [], []
        for side, det in confirmed:
            mark = time.perf_counter()
            wrist, source = absolute_wrist(frame, det, self.depth_window, self.depth_gap_mm, K=self.default_K(frame))
            sec["wrist"] += time.perf_counter() - mark
            if not (np.isfinite(wrist).all() and np.isfinite(det.kp3d_rel).all()):
                self.stats["no_wrist"] += 1
                if self.hand_filter is not None:
                    self.hand_filter.reset(side)
                continue
            mark = time.perf_counter()
            rel = det.kp3d_rel
            if self.hand_filter is not None:
                rel, wrist = self.hand_filter(side, t, rel, wrist)
            sec["filter"] += time.perf_counter() - mark
            records.append(record_from_kp3d(
                frame.index, t, side, rel + wrist, det.score, det.gesture, box=det.box, kp2d=det.kp2d,
                gesture_prob=det.gesture_prob, wrist_source=source, source=frame.origin,
            ))
            used.append((side, det))
            self.stats["records"][side] += 1
            self.stats["wrist_sources"][source] = self.stats["wrist_sources"].get(source, 0) + 1
        self.stats["frames"] += 1
        self.stats["frames_with_hands"] += bool(records)
        self.stats["detections"] += len(detections)
        self.stats["unconfirmed"] += len(detections) - len(confirmed)
        return records, used

    def stream(self, frames: Iterable[Frame]) -> Iterator[tuple[Frame, list[HandRecord], list[tuple[str, HandDetection]]]]:
        """:meth:`process` each frame in turn, yielding (frame, records, detections used)."""
        for frame in frames:
            records, used = self.process(frame)
            yield frame, records, used

    def summary(self, wall_s: float) -> dict[str, Any]:
        """The run summary: counts, per-stage ms per frame, and the whole chain's frames/s."""
        s = self.stats
        n = max(s["frames"], 1)
        return {
            "frames": s["frames"], "frames_with_hands": s["frames_with_hands"], "records": dict(s["records"]),
            "detections": s["detections"], "unconfirmed": s["unconfirmed"], "no_wrist": s["no_wrist"],
            "wrist_sources": dict(s["wrist_sources"]), "tracker": self.tracker.counters(),
            "ms_per_frame": {k: 1000.0 * v / n for k, v in s["seconds"].items()},
            "wall_s": wall_s, "fps": s["frames"] / wall_s if wall_s > 0 else float("nan"),
            "backend": self.backend.name,
        }


def run_capture(pipeline: CapturePipeline, frames: Iterable[Frame], records_path: str | Path,
                annotated_path: str | Path | None = None, header: dict[str, Any] | None = None,
                inputs: Iterable[str | Path] = (), force: bool = False, progress: bool = True,
                frame_count: int | None = None, stills: bool = False) -> dict[str, Any]:
    """Run the chain over ``frames``, writing the record stream (and the annotated video / frames;
    ``stills``: each annotated PNG is named after its image).

    Both outputs are written as the frames come and are kept up to the last frame processed when
    the run fails or is interrupted (the error names the frame). Returns the summary
    (:meth:`CapturePipeline.summary`).
    """
    meta = {"fps": pipeline.fps, "t0": pipeline.t0, "written_by": TOOL, "backend": pipeline.backend.name, **(header or {})}
    total = frame_count if frame_count is not None else (len(frames) if hasattr(frames, "__len__") else None)
    start = time.perf_counter()
    with ExitStack() as stack:
        writer = stack.enter_context(RecordWriter(records_path, TOOL, list(inputs), force, **meta))
        video = None
        if annotated_path is not None:
            video = stack.enter_context(AnnotatedWriter(annotated_path, pipeline.fps, force=force, inputs=list(inputs)))
        bar = stack.enter_context(Progress(TextColumn("capture"), BarColumn(), MofNCompleteColumn(),
                                           TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), disable=not progress))
        task = bar.add_task("capture", total=total, rate="")
        for frame, records, used in pipeline.stream(frames):
            writer.write(records)
            elapsed = time.perf_counter() - start
            rate = pipeline.stats["frames"] / elapsed if elapsed > 0 else float("nan")
            if video is not None:
                video.write(draw_frame(frame, [(side, det, det.gesture) for side, det in used], fps=rate),
                            name=frame.origin if stills else None)
            bar.update(task, advance=1, rate=f"{rate:.1f} frames/s")
    return pipeline.summary(time.perf_counter() - start)


def open_capture_source(spec: str | int, fps: float, max_frames: int | None = None):
    """(the source for ``spec`` (:func:`handkit.capture.sources.open_source`; image folders and
    datasets played at ``fps``), its frames (the first ``max_frames`` when given), their count or None)."""
    source = open_source(spec)
    if isinstance(source, (ImageSource, DatasetSource)):
        source = open_source(spec, fps=fps)
    count = source.describe().get("frames")
    if max_frames is None:
        return source, source, count
    return source, itertools.islice(source, max_frames), max_frames if count is None else min(count, max_frames)


def stills_settings(settings: Mapping[str, Any], source) -> dict[str, Any] | None:
    """The capture settings for unrelated still images, or None when ``source`` is not stills.

    ``settings["stills"]``: ``auto`` (stills when ``source`` is an :class:`ImageSource`: one photo
    or a folder of photos), ``true`` or ``false``. For stills every image is detected afresh: a hand
    is recorded the first time it is seen (``tracker.min_hits`` 1, ``max_misses`` 1), nothing is
    smoothed across images (``filter`` off) and MediaPipe runs in static-image mode (no hand
    region carried from one image into the next)."""
    mode = settings.get("stills", "auto")
    if mode not in ("auto", True, False):
        raise ValueError(f"stills: must be auto, true or false, got {mode!r}")
    if not (mode is True or (mode == "auto" and isinstance(source, ImageSource))):
        return None
    out = {**settings, "tracker": {**settings["tracker"], "min_hits": 1, "max_misses": 1}, "filter": None}
    if "mediapipe" in settings["backends"]:
        out["backends"] = {**settings["backends"],
                           "mediapipe": {**settings["backends"]["mediapipe"], "static_image_mode": True}}
    return out


def pipeline_from_settings(settings: Mapping[str, Any], fps: float) -> CapturePipeline:
    """The chain of a capture settings mapping (``conf/capture/settings.yaml``: ``backend``,
    ``backends``, ``tracker``, ``filter``, ``intrinsics``, ``fov_deg``, ``wrist``) for a source of
    ``fps`` frames/s."""
    name = settings["backend"]
    if name not in settings["backends"]:
        raise ValueError(f"backend: must be one of {sorted(settings['backends'])}, got {name!r}")
    backend = create_backend(name, **settings["backends"][name])
    tracker = HandTracker(**settings["tracker"])
    hand_filter = HandFilter(**settings["filter"]) if settings["filter"] is not None else None
    return CapturePipeline(backend, tracker, hand_filter, fps, 0.0, settings["intrinsics"], float(settings["fov_deg"]),
                           int(settings["wrist"]["depth_window"]), float(settings["wrist"]["depth_gap_mm"]))
