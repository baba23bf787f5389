"""A synthetic capture clip: a scripted two-hand motion (:func:`handkit.teleop.pilots.move_pilot`)
rendered frame by frame by the project's capsule renderer, written as a video, with its ground
truth as a record stream (for scoring a capture backend against the motion that was drawn)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from handkit.capture.annotate import VIDEO_CODECS
from handkit.capture.records import write_records
from handkit.hand.gestures import GESTURES
from handkit.outputs import atomic_output_file
from handkit.teleop.closed_loop import render_sequence
from handkit.teleop.mapping import MappingConfig
from handkit.teleop.pilots import PILOT_FPS, move_pilot

TOOL = "handkit-data synth-video"
SHAPES = ("circle", "square", "figure8")


def write_synth_video(out: str | Path, seconds: float = 2.0, size: int = 256, shape: str = "circle",
                      gesture: str = "5", radius_m: float = 0.05, seed: int = 0, truth: str | Path | None = None,
                      force: bool = False) -> dict:
    """Render ``seconds`` of both hands tracing ``shape`` (radius ``radius_m`` m in the robot frame,
    one period over the clip) holding ``gesture``, at ``size``² px and 30 frames/s, into the video
    ``out`` (.mp4 or .avi); ``truth``: also write the drawn hands as a record stream (JSON Lines).
    Returns a summary (frames, size, K, paths)."""
    out = Path(out)
    if out.suffix.lower() not in VIDEO_CODECS:
        raise ValueError(f"--out: {out} must end with one of {sorted(VIDEO_CODECS)}")
    if shape not in SHAPES:
        raise ValueError(f"--shape must be one of {SHAPES}, got {shape!r}")
    if gesture not in GESTURES:
        raise ValueError(f"--gesture must be one of {sorted(GESTURES)}, got {gesture!r}")
    if not 0.1 <= seconds <= 60.0 or not 64 <= size <= 1024:
        raise ValueError(f"--seconds must be in [0.1, 60] and --size in [64, 1024], got {seconds}, {size}")
    mapping = MappingConfig.from_dict({"arms": ["left", "right"]})
    frames = move_pilot(shape, mapping, duration_s=seconds, radius_m=radius_m, period_s=seconds, gesture=gesture,
                        fps=PILOT_FPS)
    seq = render_sequence(frames, gesture, size, seed)
    with atomic_output_file(out, TOOL, force=force) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*VIDEO_CODECS[out.suffix.lower()]), PILOT_FPS,
                                 (size, size))
        if not writer.isOpened():
            raise OSError(f"{out}: OpenCV cannot write this video format here")
        for rgb in seq.rgb:
            writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        writer.release()
    if truth is not None:
        with atomic_output_file(truth, TOOL, inputs=[out], force=force) as tmp:
            write_records(tmp, seq.truth, fps=PILOT_FPS, source=str(out), K=np.asarray(seq.K).tolist(),
                          generator=f"synth-video shape={shape} gesture={gesture} seed={seed}")
    return {"out": str(out), "frames": len(seq.rgb), "size": size, "fps": PILOT_FPS, "K": seq.K.tolist(),
            "truth": None if truth is None else str(truth)}
