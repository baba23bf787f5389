"""The per-hand capture record and its JSON Lines stream file (schema version 1.2).

One record is one hand seen in one camera frame. Units and frames follow handkit: mm in the
colour camera frame (x right, y down, z forward), joints in the canonical 21-joint order of
:mod:`handkit.skeleton`, quaternions (w, x, y, z).

File layout (UTF-8, one JSON object per line)::

    {"schema": "handkit.hand_records", "version": "1.1", ...free metadata}
    {"frame": 0, "t": 0.0, "side": "right", "score": 0.98, "kp3d_rel": [[x, y, z] x 21],
     "wrist": [x, y, z], "quat": [w, x, y, z], "gesture": "5", "source": "IMG_0042.jpg"}
    ...

``frame`` groups the records of one camera frame (a frame index with no line is a frame with no
hand); ``t`` is the frame time in s; ``kp3d_rel`` are the joints root-relative (wrist = joint 0
at the origin; the dataset schema's ``kp3d`` minus the wrist); ``wrist`` is the absolute wrist
position; ``quat`` the palm orientation of
:func:`handkit.hand.joint_geometry.palm_frame`; ``gesture`` is optional (null); ``source`` is the
file the frame came from, relative to the capture's source root (an image of a folder, a photo or
a video's file name; absent for a camera). A number may be null,
read as NaN: a failed estimate, which the teleop mapping treats as a missing hand.

Versions. :func:`write_records` writes version 1.2. :func:`read_records` also reads versions 1.1
(without ``source``) and 1.0, whose ``kp3d_rel`` field was named ``joints`` (:data:`RENAMED_FIELDS`)
and which had no optional fields (:data:`OPTIONAL_SINCE`).

Timing. The header may give the stream's frame rate ``fps`` (frames/s, default
:data:`DEFAULT_STREAM_FPS`) and ``t0``, the time of frame 0 in s (default 0). Frame ``i``'s nominal
time is ``t0 + i / fps``; a record's ``t`` is the moment the frame was actually captured, which
may jitter around it by less than :data:`FRAME_TIME_TOLERANCE` of a frame period (so it can never
belong to a neighbouring frame). :func:`read_records` (and :func:`write_records`, before writing)
refuses, naming the file and line, a stream whose

- ``t`` is negative or not finite, or differs from its frame's nominal time by more than the tolerance;
- frames or times go backwards from one line to the next (they must not decrease), or the records
  of one frame carry different times;
- last frame lies more than ``max_duration_s`` (:data:`MAX_STREAM_DURATION_S`) after the start, or
  whose records leave a gap (from the start to the first record, or between two records) longer
  than ``max_gap_s`` (:data:`MAX_RECORD_GAP_S`): a frame index of 5 000 000 is refused instead of
  becoming five million empty frames.

Frame drives, time is checked. The teleop loop consumes a stream *by frame index*: control frame
``i`` of the fixed-rate servo loop (``benchmark.frame_rate``, ROBOT.md §5) gets the records whose
``frame`` is ``i``, and an index with no record is a frame with no hand (the mapping holds). ``t``
is not used to place records (a jittered capture time stays in its slot, and resampling by time
would merge or drop frames); it is validated against the frame index instead, so the two can never
disagree by more than half a frame. A stream whose header rate differs from the loop's rate is
refused (it would otherwise be replayed faster or slower than it was captured).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from handkit.hand.joint_geometry import palm_frame
from handkit.outputs import atomic_output_file, normal_mode
from handkit.rotations import quat_angle, quat_inverse, quat_multiply, rotmat_to_quat
from handkit.skeleton import INDEX_MCP, LITTLE_MCP, NUM_HAND_JOINTS, WRIST

if TYPE_CHECKING:
    from handkit.data.schema import HandDataset

RECORD_SCHEMA = "handkit.hand_records"
RECORD_SCHEMA_VERSION = "1.2"
#: Every version the reader takes, oldest first.
READ_VERSIONS = ("1.0", "1.1", "1.2")
#: Older versions still read: version -> {field name in that version's files: record field}.
RENAMED_FIELDS: dict[str, dict[str, str]] = {"1.0": {"joints": "kp3d_rel"}}
RECORD_SIDES = ("left", "right")
#: Record fields in file order: (name, array shape or None for a scalar).
RECORD_FIELDS: tuple[tuple[str, tuple[int, ...] | None], ...] = (
    ("frame", None),
    ("t", None),
    ("side", None),
    ("score", None),
    ("kp3d_rel", (NUM_HAND_JOINTS, 3)),
    ("wrist", (3,)),
    ("quat", (4,)),
    ("gesture", None),
)
#: Optional fields (absent or null = not known), in file order: (name, array shape or None for a
#: scalar). ``box`` (4,) xyxy px and ``kp2d`` (21, 2) px in the frame the hand was seen in;
#: ``gesture_prob`` the classifier's probability of ``gesture``; ``wrist_source`` how the absolute
#: wrist was obtained, one of :data:`WRIST_SOURCES`; ``source`` the frame's file, relative to the
#: capture source's root.
OPTIONAL_FIELDS: tuple[tuple[str, tuple[int, ...] | None], ...] = (
    ("box", (4,)),
    ("kp2d", (NUM_HAND_JOINTS, 2)),
    ("gesture_prob", None),
    ("wrist_source", None),
    ("source", None),
)
#: The version that introduced each optional field (a file of an older version may not hold it).
OPTIONAL_SINCE = {"box": "1.1", "kp2d": "1.1", "gesture_prob": "1.1", "wrist_source": "1.1", "source": "1.2"}
#: ``depth``: the depth frame at the wrist; ``size_prior``: K and the hand's size in mm (no depth).
WRIST_SOURCES = ("depth", "size_prior")
#: Frame rate (frames/s) of a stream file whose header has no ``fps``: the teleop benchmark's 30 Hz.
DEFAULT_STREAM_FPS = 30.0
#: Longest stream accepted, s: the last frame's nominal time after ``t0``. Ten minutes covers
#: every teleop scenario (the paper's tasks take < 100 s) with room; a longer capture is refused
#: (pass ``max_duration_s``) rather than simulated for hours.
MAX_STREAM_DURATION_S = 600.0
#: Longest stretch without any record, s: from the stream start to the first record, or between
#: two consecutive records (a pilot out of view for a minute is a broken capture, not a pause).
MAX_RECORD_GAP_S = 60.0
#: A record's ``t`` may differ from its frame's nominal time ``t0 + frame / fps`` by at most this
#: fraction of a frame period (the scripted pilots' capture jitter is clipped to 0.45).
FRAME_TIME_TOLERANCE = 0.5
#: A read quaternion's norm may differ from 1 by this much (rounding in a file), and is normalised.
QUAT_NORM_TOL = 1e-3
#: Largest angle, deg, between a read quaternion and the palm frame of the record's own joints.
QUAT_PALM_TOL_DEG = 5.0
#: The palm frame is defined when the angle between wrist -> index MCP and wrist -> little MCP has a
#: sine above this (a real hand's is about 0.6; a flat or collapsed palm is the mapping's degenerate hand).
PALM_DEFINED_SIN = 0.1
#: The records of one frame share its capture time up to this, s.
SAME_FRAME_TIME_TOL_S = 1e-6


@dataclasses.dataclass(frozen=True)
class HandRecord:
    """One hand in one frame: frame index, time t (s), side, detector score in [0, 1], root-relative
    joints ``kp3d_rel`` (21, 3) mm, absolute wrist (3,) mm (camera frame), palm quaternion (4,) wxyz,
    gesture, and the optional capture fields of :data:`OPTIONAL_FIELDS` (None = not known)."""

    frame: int
    t: float
    side: str
    score: float
    kp3d_rel: np.ndarray
    wrist: np.ndarray
    quat: np.ndarray
    gesture: str | None = None
    box: np.ndarray | None = None
    kp2d: np.ndarray | None = None
    gesture_prob: float | None = None
    wrist_source: str | None = None
    source: str | None = None

    def __post_init__(self):
        if self.side not in RECORD_SIDES:
            raise ValueError(f"HandRecord.side: must be one of {RECORD_SIDES}, got {self.side!r}")
        if self.wrist_source is not None and self.wrist_source not in WRIST_SOURCES:
            raise ValueError(f"HandRecord.wrist_source: must be one of {WRIST_SOURCES} or None, got {self.wrist_source!r}")
        for name, shape in RECORD_FIELDS + OPTIONAL_FIELDS:
            if shape is None or getattr(self, name) is None:
                continue
            value = np.array(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"HandRecord.{name}: expected shape {shape}, got {value.shape}")
            value.flags.writeable = False
            object.__setattr__(self, name, value)

    @property
    def kp3d(self) -> np.ndarray:
        """(21, 3) absolute joints in mm, camera frame."""
        return self.kp3d_rel + self.wrist

    @property
    def is_finite(self) -> bool:
        """True when kp3d_rel, wrist, quat and score hold no NaN / inf."""
        return bool(
            np.isfinite(self.kp3d_rel).all() and np.isfinite(self.wrist).all() and np.isfinite(self.quat).all()
        ) and math.isfinite(self.score)


def record_from_kp3d(
    frame: int, t: float, side: str, kp3d: np.ndarray, score: float = 1.0, gesture: str | None = None,
    **capture: Any,
) -> HandRecord:
    """Build a record from absolute camera-frame joints ``kp3d`` (21, 3) mm: root-relative joints,
    the wrist and the palm quaternion of :func:`handkit.hand.joint_geometry.palm_frame`. ``capture``:
    the optional fields (:data:`OPTIONAL_FIELDS`)."""
    j = np.asarray(kp3d, dtype=np.float64)
    wrist = j[WRIST]
    return HandRecord(
        frame, float(t), side, float(score), j - wrist, wrist, rotmat_to_quat(palm_frame(j, side)), gesture,
        **capture,
    )


def _json_array(a: np.ndarray) -> list:
    return np.where(np.isfinite(a), a, None).tolist()


def record_to_dict(rec: HandRecord) -> dict[str, Any]:
    """Record -> the JSON object of one line (NaN / inf written as null)."""
    return {
        "frame": int(rec.frame),
        "t": float(rec.t),
        "side": rec.side,
        "score": float(rec.score) if math.isfinite(rec.score) else None,
        "kp3d_rel": _json_array(rec.kp3d_rel),
        "wrist": _json_array(rec.wrist),
        "quat": _json_array(rec.quat),
        "gesture": rec.gesture,
    } | {name: (_json_array(value) if shape else value) for name, shape in OPTIONAL_FIELDS
         if (value := getattr(rec, name)) is not None}


def _number_array(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=object)
    except ValueError as e:
        raise ValueError(f"{where}: not a regular array ({e})") from e
    if arr.shape != shape:
        raise ValueError(f"{where}: expected shape {shape}, got {arr.shape}")
    flat = arr.reshape(-1)
    bad = [v for v in flat if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)))]
    if bad:
        raise ValueError(f"{where}: values must be numbers or null, got {bad[0]!r}")
    return np.array([np.nan if v is None else float(v) for v in flat]).reshape(shape)


def checked_quat(quat: np.ndarray, kp3d: np.ndarray, side: str, where: str) -> np.ndarray:
    """A read record's palm quaternion, normalised: ValueError naming ``where`` when its norm is
    off unit by more than :data:`QUAT_NORM_TOL` (not a rotation) or, where the joints define a palm
    frame (finite, the wrist / index MCP / little MCP triangle not flat: :data:`PALM_DEFINED_SIN`),
    when it turns more than :data:`QUAT_PALM_TOL_DEG` away from it (the record contradicts itself:
    the mapping would follow a wrong orientation). NaN stays NaN."""
    if not np.isfinite(quat).all():
        return quat
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        raise ValueError(f"{where}: field 'quat' {quat.tolist()} is not a unit quaternion (norm {norm:.4g})")
    if abs(norm - 1.0) > 1e-12:  # a unit quaternion as written stays bit for bit what it was
        quat = quat / norm
    a, b = kp3d[INDEX_MCP] - kp3d[WRIST], kp3d[LITTLE_MCP] - kp3d[WRIST]
    spread = float(np.linalg.norm(np.cross(a, b)))  # |a||b| sin: the palm triangle's spread
    if np.isfinite(kp3d).all() and spread > PALM_DEFINED_SIN * float(np.linalg.norm(a) * np.linalg.norm(b)):
        palm = rotmat_to_quat(palm_frame(kp3d, side))
        off = float(np.degrees(quat_angle(quat_multiply(quat_inverse(palm), quat))))
        if off > QUAT_PALM_TOL_DEG:
            raise ValueError(f"{where}: field 'quat' is {off:.0f} deg from the palm frame of the record's own joints "
                             f"(more than {QUAT_PALM_TOL_DEG:g}): quat and kp3d_rel / wrist disagree")
    return quat


def record_from_dict(obj: Any, where: str = "record", version: str = RECORD_SCHEMA_VERSION) -> HandRecord:
    """Validate one JSON object of a ``version`` file -> record; errors name ``where`` (e.g.
    ``"file.jsonl:3"``) and the field as that version names it."""
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(obj).__name__}")  # noqa: TRY004 (a file error)
    file_name = {new: old for old, new in RENAMED_FIELDS.get(version, {}).items()}
    names = [file_name.get(n, n) for n, _ in RECORD_FIELDS]
    missing = [n for n in names if n not in obj and n != "gesture"]
    if missing:
        raise ValueError(f"{where}: missing field {missing[0]!r}")
    optional = [n for n, _ in OPTIONAL_FIELDS
                if READ_VERSIONS.index(OPTIONAL_SINCE[n]) <= READ_VERSIONS.index(version)]
    unknown = sorted(set(obj) - set(names) - set(optional))
    if unknown:
        raise ValueError(f"{where}: unknown field {unknown[0]!r}")
    frame = obj["frame"]
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        raise ValueError(f"{where}: field 'frame' must be a non-negative integer, got {frame!r}")
    t = obj["t"]
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise ValueError(f"{where}: field 't' must be a finite number (s), got {t!r}")
    if obj["side"] not in RECORD_SIDES:
        raise ValueError(f"{where}: field 'side' must be one of {RECORD_SIDES}, got {obj['side']!r}")
    score = obj["score"]
    if score is not None and (isinstance(score, bool) or not isinstance(score, (int, float))):
        raise ValueError(f"{where}: field 'score' must be a number or null, got {score!r}")
    gesture = obj.get("gesture")
    if gesture is not None and not isinstance(gesture, str):
        raise ValueError(f"{where}: field 'gesture' must be a string or null, got {gesture!r}")
    arrays = {n: _number_array(obj[file_name.get(n, n)], s, f"{where}: field {file_name.get(n, n)!r}")
              for n, s in RECORD_FIELDS if s is not None}
    for name, shape in OPTIONAL_FIELDS:
        value = obj.get(name)
        if value is None or name not in optional:
            continue
        if shape is not None:
            arrays[name] = _number_array(value, shape, f"{where}: field {name!r}")
        elif name == "gesture_prob":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise ValueError(f"{where}: field 'gesture_prob' must be a probability in [0, 1] or null, got {value!r}")
            arrays[name] = float(value)
        elif name == "source":
            if not isinstance(value, str) or not value:
                raise ValueError(f"{where}: field 'source' must be a file name (a non-empty string) or null, got {value!r}")
            arrays[name] = value
        elif value not in WRIST_SOURCES:
            raise ValueError(f"{where}: field 'wrist_source' must be one of {WRIST_SOURCES} or null, got {value!r}")
        else:
            arrays[name] = value
    arrays["quat"] = checked_quat(arrays["quat"], arrays["kp3d_rel"] + arrays["wrist"], obj["side"], where)
    return HandRecord(
        frame=frame,
        t=float(t),
        side=obj["side"],
        score=float("nan") if score is None else float(score),
        gesture=gesture,
        **arrays,
    )


class StreamTiming:
    """Checks the timing of a record stream line by line (see the module docstring, "Timing").

    ``fps`` frames/s, ``t0`` the time of frame 0 (s); ``max_duration_s`` / ``max_gap_s`` bound the
    last frame's time after the start and the stretch without a record. :meth:`check` raises
    ValueError naming ``where`` (e.g. ``"file.jsonl:3"``).
    """

    def __init__(self, fps: float = DEFAULT_STREAM_FPS, t0: float = 0.0,
                 max_duration_s: float = MAX_STREAM_DURATION_S, max_gap_s: float = MAX_RECORD_GAP_S):
        for name, value, positive in (("fps", fps, True), ("t0", t0, False), ("max_duration_s", max_duration_s, True),
                                      ("max_gap_s", max_gap_s, True)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
                value <= 0 if positive else value < 0
            ):
                raise ValueError(
                    f"StreamTiming.{name}: expected a finite {'positive' if positive else 'non-negative'} number, "
                    f"got {value!r}"
                )
        self.fps, self.t0 = float(fps), float(t0)
        self.max_duration_s, self.max_gap_s = float(max_duration_s), float(max_gap_s)
        self.prev: tuple[int, float] | None = None  # (frame, t) of the last record checked

    @classmethod
    def from_header(cls, header: dict[str, Any], where: str, fps: float | None = None,
                    max_duration_s: float = MAX_STREAM_DURATION_S,
                    max_gap_s: float = MAX_RECORD_GAP_S) -> StreamTiming:
        """The timing of a stream with this ``header`` (its ``fps`` / ``t0`` keys). ``fps``, when
        given, is the rate the consumer plays the stream at: a header rate that differs is refused,
        and a header without one is read at it."""
        values = {}
        for key, positive in (("fps", True), ("t0", False)):
            if key not in header:
                continue
            v = header[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (
                v <= 0 if positive else v < 0
            ):
                raise ValueError(
                    f"{where}: field {key!r} must be a finite {'positive' if positive else 'non-negative'} "
                    f"number, got {v!r}"
                )
            values[key] = float(v)
        if fps is not None and "fps" in values and not math.isclose(values["fps"], fps, rel_tol=1e-9):
            raise ValueError(
                f"{where}: the stream was captured at fps {values['fps']:g} but is to be played at {fps:g} "
                "frames/s; resample it or set the loop's frame rate to match"
            )
        rate = values.get("fps", DEFAULT_STREAM_FPS if fps is None else fps)
        return cls(rate, values.get("t0", 0.0), max_duration_s, max_gap_s)

    def check(self, frame: int, t: float, where: str) -> None:
        """Check the next record (frame index, time s) of the stream."""
        period = 1.0 / self.fps
        if not math.isfinite(t) or t < 0:
            raise ValueError(f"{where}: field 't' must be a finite non-negative time (s), got {t!r}")
        if frame > self.max_duration_s * self.fps + 1e-9:  # compared as numbers: a huge int cannot overflow
            seconds = frame / self.fps if frame < 10**15 else math.inf
            raise ValueError(
                f"{where}: frame {frame} lies {seconds:.6g} s into the stream (fps {self.fps:g}), past the "
                f"longest stream accepted ({self.max_duration_s:g} s, MAX_STREAM_DURATION_S / max_duration_s)"
            )
        nominal = self.t0 + frame * period
        if self.prev is None:
            gap, since = frame * period, "the stream start"
        else:
            prev_frame, prev_t = self.prev
            if frame < prev_frame:
                raise ValueError(f"{where}: frame {frame} comes after frame {prev_frame}; frames must not decrease")
            if t < prev_t - (SAME_FRAME_TIME_TOL_S if frame == prev_frame else 0.0):
                raise ValueError(f"{where}: t = {t!r} s comes after t = {prev_t!r} s; times must not decrease")
            if frame == prev_frame and abs(t - prev_t) > SAME_FRAME_TIME_TOL_S:
                raise ValueError(
                    f"{where}: t = {t!r} s, but an earlier record of frame {frame} has t = {prev_t!r} s; "
                    "the records of one frame share its time"
                )
            gap, since = (frame - prev_frame) * period, f"the previous record (frame {prev_frame})"
        if gap > self.max_gap_s:
            raise ValueError(
                f"{where}: frame {frame} comes {gap:.6g} s after {since}; more than {self.max_gap_s:g} s without a "
                "record (MAX_RECORD_GAP_S / max_gap_s) is refused"
            )
        if abs(t - nominal) > FRAME_TIME_TOLERANCE * period + 1e-9:
            raise ValueError(
                f"{where}: t = {t!r} s does not match frame {frame}, whose time is t0 + frame / fps = {nominal:.6g} s "
                f"(t0 {self.t0:g}, fps {self.fps:g}; tolerance {FRAME_TIME_TOLERANCE:g} frame)"
            )
        self.prev = (frame, t)


def write_records(path: str | os.PathLike, frames: Sequence[Sequence[HandRecord]], **meta: Any) -> Path:
    """Write a stream (frames of records) as JSON Lines with a header line; atomic (temp file +
    rename). ``meta`` (JSON-serialisable) goes into the header; its ``fps`` / ``t0`` set the
    stream's timing, which is checked as :func:`read_records` does, so that nothing is written that
    would be refused when read. Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {"schema": RECORD_SCHEMA, "version": RECORD_SCHEMA_VERSION, **meta}
    timing = StreamTiming.from_header(header, where=f"write_records({path}): header")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(json.dumps(header) + "\n")
            for i, recs in enumerate(frames):
                for j, rec in enumerate(recs):
                    timing.check(rec.frame, rec.t, f"write_records({path}): frames[{i}][{j}]")
                    f.write(json.dumps(record_to_dict(rec), allow_nan=False) + "\n")
        normal_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


class RecordWriter:
    """Write a stream as it is captured: the header on opening, then each frame's records with
    :meth:`write`. A context manager: the lines go to a temporary file beside ``path`` that is
    renamed into place on exit, also when the capture fails or is interrupted, so the records
    written before the failure are kept (:func:`handkit.outputs.atomic_output_file` with
    ``keep_partial``: ``path`` may replace only a file a handkit tool wrote, ``force`` any file,
    never one of ``inputs``). The timing is checked as :func:`read_records` checks it."""

    def __init__(self, path: str | os.PathLike, tool: str, inputs: Sequence[str | os.PathLike] = (),
                 force: bool = False, **meta: Any):
        self.path = Path(path)
        self.header = {"schema": RECORD_SCHEMA, "version": RECORD_SCHEMA_VERSION, **meta}
        self.timing = StreamTiming.from_header(self.header, where=f"RecordWriter({self.path}): header")
        self._guard = atomic_output_file(self.path, tool, inputs, force, keep_partial=True)
        self._file = None
        self.count = 0

    def __enter__(self) -> Self:
        tmp = self._guard.__enter__()
        self._file = open(tmp, "w", encoding="utf-8")  # closed in __exit__
        self._file.write(json.dumps(self.header) + "\n")
        return self

    def write(self, records: Sequence[HandRecord]) -> None:
        """Append the records of one frame (in frame order)."""
        for rec in records:
            self.timing.check(rec.frame, rec.t, f"RecordWriter({self.path}): record {self.count}")
            self._file.write(json.dumps(record_to_dict(rec), allow_nan=False) + "\n")
            self.count += 1
        self._file.flush()

    def __exit__(self, *exc) -> bool | None:
        self._file.close()
        return self._guard.__exit__(*exc)


def read_records(
    path: str | os.PathLike,
    fps: float | None = None,
    max_duration_s: float = MAX_STREAM_DURATION_S,
    max_gap_s: float = MAX_RECORD_GAP_S,
) -> tuple[dict[str, Any], list[list[HandRecord]]]:
    """Read and validate a stream file -> (header, frames); frames[i] holds the records whose
    ``frame`` is i (empty where none). Errors name the file, line number and field.

    The timing is checked as the module docstring says ("Timing"). ``fps`` is the rate the caller
    plays the stream at (the teleop loop's frame rate): a header ``fps`` that differs is refused, a
    header without one is read at it (at :data:`DEFAULT_STREAM_FPS` when None too).
    """
    path = Path(path)
    header: dict[str, Any] | None = None
    timing: StreamTiming | None = None
    records: list[HandRecord] = []
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, start=1):
            where = f"{path}:{lineno}"
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as e:
                raise ValueError(f"{where}: invalid JSON ({e.msg})") from e
            if header is None:
                if not isinstance(obj, dict) or obj.get("schema") != RECORD_SCHEMA:
                    raise ValueError(f"{where}: first line must be a header with schema {RECORD_SCHEMA!r}")
                if obj.get("version") not in READ_VERSIONS:
                    raise ValueError(
                        f"{where}: field 'version' is {obj.get('version')!r}, this reader supports "
                        f"{', '.join(map(repr, READ_VERSIONS))}"
                    )
                header = obj
                timing = StreamTiming.from_header(header, where, fps, max_duration_s, max_gap_s)
                continue
            rec = record_from_dict(obj, where, header["version"])
            timing.check(rec.frame, rec.t, where)
            records.append(rec)
    if header is None:
        raise ValueError(f"{path}: empty file, no header line")
    num_frames = 1 + max((r.frame for r in records), default=-1)
    frames: list[list[HandRecord]] = [[] for _ in range(num_frames)]
    for rec in records:
        frames[rec.frame].append(rec)
    return header, frames


def _label(value: Any) -> str | None:
    """A string table cell, or None for null / NaN / empty."""
    return value if isinstance(value, str) and value else None


def records_from_dataset(
    ds: HandDataset,
    fps: float = 30.0,
    split: str | None = None,
    sequence: str | None = None,
    unknown_side: str = "right",
    max_duration_s: float = MAX_STREAM_DURATION_S,
) -> list[list[HandRecord]]:
    """Hand sequences from a unified-format dataset: each sample (ordered by frame index, then
    sample id) is a frame at ``t = position / fps``; each hand instance with all 21 kp3d joints
    in the colour camera frame becomes a record (score 1, instance gesture or else the sample's).
    ``split`` / ``sequence`` select samples; hands of unknown side are given ``unknown_side``.
    A selection longer than ``max_duration_s`` at ``fps`` is refused (select a ``sequence``)."""
    if unknown_side not in RECORD_SIDES:
        raise ValueError(
            f"records_from_dataset: unknown_side must be one of {RECORD_SIDES}, got {unknown_side!r}"
        )
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"records_from_dataset: fps must be a finite positive number, got {fps!r}")
    samples = ds.samples.to_pandas()
    if split is not None:
        samples = samples[samples["split"] == split]
    if sequence is not None:
        samples = samples[samples["sequence"] == sequence]
    if (len(samples) - 1) / fps > max_duration_s:
        raise ValueError(
            f"records_from_dataset: split={split!r} sequence={sequence!r} holds {len(samples)} samples, "
            f"{(len(samples) - 1) / fps:.6g} s at {fps:g} frames/s: longer than the longest stream accepted "
            f"({max_duration_s:g} s, MAX_STREAM_DURATION_S); select one sequence"
        )
    samples = samples.assign(_fi=samples["frame_index"].fillna(-1)).sort_values(
        ["_fi", "sample_id"], kind="stable"
    )
    inst = ds.instances.to_pandas()[["sample_id", "hand_side", "kp3d_frame", "gesture"]].reset_index(
        drop=True
    )
    kp3d = ds.array("instances", "kp3d")
    by_sample: dict[str, list[int]] = {}
    for row, sid in enumerate(inst["sample_id"]):
        by_sample.setdefault(sid, []).append(row)
    frames: list[list[HandRecord]] = []
    for i, (sid, gesture) in enumerate(zip(samples["sample_id"], samples["gesture"])):
        recs = []
        for row in by_sample.get(sid, []):
            joints = kp3d[row]
            if inst.at[row, "kp3d_frame"] != "color_camera" or not np.isfinite(joints).all():
                continue
            side = inst.at[row, "hand_side"]
            recs.append(
                record_from_kp3d(
                    frame=i,
                    t=i / fps,
                    side=side if side in RECORD_SIDES else unknown_side,
                    kp3d=joints,
                    gesture=_label(inst.at[row, "gesture"]) or _label(gesture),
                )
            )
        frames.append(recs)
    return frames
