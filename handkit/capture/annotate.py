"""The annotated output of a capture: each frame with its hands drawn (:func:`draw_frame`), written
as a video or a folder of PNG frames (:class:`AnnotatedWriter`)."""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Self

import cv2
import numpy as np

from handkit.capture.types import Frame, HandDetection
from handkit.checks import check_number
from handkit.outputs import OutputError, atomic_output_dir, atomic_output_file
from handkit.viz import SIDE_COLORS, draw_hand, draw_hand_instance, draw_label, letterbox

log = logging.getLogger(__name__)

TOOL = "handkit-capture"
#: Video suffix -> FourCC; both encode headless with opencv-python-headless's FFmpeg (H.264 / avc1 does not).
VIDEO_CODECS = {".mp4": "mp4v", ".avi": "MJPG"}

#: One hand to draw: (side of its track, the backend's detection, gesture label or None).
HandToDraw = tuple[str, HandDetection, str | None]


def draw_frame(frame: Frame, hands: Sequence[HandToDraw], fps: float | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB copy of ``frame.rgb`` with, per hand, the box and an L / R / ? label with
    the detection score in the side's colour, the 21-joint skeleton from ``kp2d`` (px; NaN joints
    left out) and the gesture under the box; top left: frame index, t (s) and, if given and finite,
    ``fps`` (the measured processing rate, frames/s). A hand whose box is not finite gets its skeleton only."""
    img = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)
    h, w = img.shape[:2]
    thickness = max(1, round(min(h, w) / 240))
    scale = 0.4 * thickness
    for side, det, gesture in hands:
        box = np.asarray(det.box, np.float64)
        if np.isfinite(box).all():
            draw_hand_instance(img, box, side, det.kp2d, score=float(det.score), thickness=thickness)
            if gesture:
                (_, th), base = cv2.getTextSize(gesture, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
                color = SIDE_COLORS.get(side, SIDE_COLORS["unknown"])
                draw_label(img, gesture, (box[0], box[3] + th + base + 2), color, scale)
        else:
            draw_hand(img, det.kp2d, thickness=thickness)
    text = f"#{frame.index}  t {frame.t:.2f} s" + (f"  {fps:.1f} fps" if fps is not None and math.isfinite(fps) else "")
    draw_label(img, text, (0, 0), (30, 30, 30), scale, text_color=(255, 255, 255))
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class AnnotatedWriter:
    """Writes RGB uint8 frames to ``out_path``: a video if it ends with .mp4 / .avi
    (:data:`VIDEO_CODECS`, at ``fps`` frames/s), else a folder of ``000000.png``, ``000001.png``, ...
    or, for frames written with a ``name`` (a still's file), ``<its stem>.png`` at the frame's own size.

    Through the output guard of :mod:`handkit.outputs`, checked when the writer is made: a video
    overwrites only a file a handkit tool wrote, a folder replaces only an absent, empty or handkit
    folder (``force`` lifts both), and the output is never one of ``inputs`` nor inside one. Frames
    go to a temporary beside the target, renamed onto it by :meth:`close`.

    A video takes its size from the first frame; a later frame of another size is letterboxed into
    it, and odd widths / heights are padded to even ones (black, right / bottom; the encoders
    would crop them). Used as a context manager, the output is finalised on leaving the block,
    also when an exception (Ctrl-C, SIGTERM turned into SystemExit) ends it: what was written so
    far is kept, so a capture that stops on a bad frame still leaves a watchable partial video.
    Only a writer that received no frame leaves nothing (and :meth:`close` then raises ValueError).
    """

    def __init__(self, out_path: str | os.PathLike, fps: float, force: bool = False,
                 inputs: Iterable[str | os.PathLike | None] = ()):
        self.out = Path(out_path)
        self.fps = float(check_number(f"{out_path}: fps", fps, 0.0, 10000.0, lo_open=True))
        self.codec = VIDEO_CODECS.get(self.out.suffix.lower())
        inputs = list(inputs)
        guard = (atomic_output_file if self.codec else atomic_output_dir)(self.out, TOOL, inputs, force)
        self._tmp: Path = guard.__enter__()
        self._guard: Any = guard
        self._video: cv2.VideoWriter | None = None
        self.size: tuple[int, int] | None = None  # (width, height) px of the video
        self.count = 0
        self.closed = False
        self._names: set[str] = set()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        elif self.count == 0:
            self._abort()
        else:
            try:
                self.close()
            except Exception:  # the block's own exception is the one to report
                log.exception("%s: could not finalise the partial output", self.out)
        return False

    def _to_video_size(self, bgr: np.ndarray) -> np.ndarray:
        h, w = bgr.shape[:2]
        if self.size is None:
            self.size = (w + w % 2, h + h % 2)
            fourcc = cv2.VideoWriter_fourcc(*self.codec)
            self._video = cv2.VideoWriter(str(self._tmp), fourcc, self.fps, self.size)
            if not self._video.isOpened():
                raise OSError(f"{self.out}: OpenCV cannot open a {self.codec} video writer for {self.out.suffix}")
        W, H = self.size
        if (w, h) == (W, H):
            return bgr
        if w <= W and h <= H and (W - w, H - h) == (w % 2, h % 2):
            return cv2.copyMakeBorder(bgr, 0, H - h, 0, W - w, cv2.BORDER_CONSTANT, value=(0, 0, 0))
        return letterbox(bgr, W, H)[0]

    def png_name(self, name: str | None) -> str:
        """The PNG file of the next frame: ``<stem of name>.png`` (the full name + ``.png`` when two
        stills share a stem, the frame number when that is taken too), or ``<frame number>.png``."""
        for candidate in ((f"{Path(name).stem}.png", f"{Path(name).name}.png") if name else ()):
            if candidate not in self._names:
                return candidate
        return f"{self.count:06d}.png"

    def write(self, rgb: np.ndarray, name: str | None = None) -> None:
        """Append one (H, W, 3) uint8 RGB frame; ``name``: the still it shows (a folder's PNG is named
        after it)."""
        if self.closed:
            raise ValueError(f"{self.out}: the writer is closed")
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"{self.out}: frame {self.count} must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
        if self.codec:
            bgr = self._to_video_size(bgr)
            self._video.write(bgr)
        else:
            path = self._tmp / self.png_name(name)
            if not cv2.imwrite(str(path), bgr):
                raise OSError(f"{self.out}: cannot write frame {self.count} ({path.name})")
            self._names.add(path.name)
        self.count += 1

    def close(self) -> None:
        """Finalise: rename the temporary onto the output. ValueError (nothing kept) if no frame was written."""
        if self.closed:
            return
        if self.count == 0:
            self._abort()
            raise ValueError(f"{self.out}: no frame was written, so nothing was saved")
        self.closed = True
        if self._video is not None:
            self._video.release()
        self._guard.__exit__(None, None, None)

    def _abort(self) -> None:
        """Drop the temporary (the guard's cleanup on failure); the old output stays."""
        self.closed = True
        if self._video is not None:
            self._video.release()
        err = OutputError(f"{self.out}: aborted")
        self._guard.__exit__(OutputError, err, None)
