"""Frame sources: iterables of :class:`~handkit.capture.types.Frame` from image files or folders,
video files, webcams, unified-format datasets and RealSense ``.bag`` recordings.

Every source has ``name`` (for error messages), ``fps`` (frames/s: the video's rate, a folder's or
dataset's nominal rate argument, the bag's colour stream rate) and :meth:`describe` (a dict for a
stream header: kind, path, fps, frames (None if unknown), width, height (None if unknown or mixed)).
Iterating a source again starts it over (a webcam is reopened).

Errors: a file, video or frame that cannot be read raises :class:`CaptureSourceError` naming the
file and the frame index, after the frames before it were yielded, so a caller can keep what it
wrote from them. :func:`open_source` picks the source from a spec string.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from handkit.capture.types import Frame
from handkit.checks import check_number
from handkit.data.depth import load_depth_mm
from handkit.data.schema import column_array, read_dataset

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
#: Frame rate assumed when a video or webcam reports none (CAP_PROP_FPS of 0 or NaN), frames/s.
FALLBACK_FPS = 30.0
#: Largest webcam index accepted (OpenCV's V4L2 backend numbers /dev/video0 ...).
MAX_CAMERA_INDEX = 1023
#: Depth encodings decoded to mm (``unknown`` is not known to be mm, so it gives no depth).
MM_DEPTH_ENCODINGS = ("uint16_mm", "rhd_rg8_5m")
#: Bytes at a PNG / JPEG file's end searched for its end marker (a cut file is refused).
_TRAILER_BYTES = 1024
_END_MARKERS = ((b"\x89PNG", b"IEND\xaeB`\x82"), (b"\xff\xd8", b"\xff\xd9"))


class CaptureSourceError(ValueError):
    """A source or one of its frames cannot be read; the message names the file and frame index."""


def _natural_key(name: str) -> list:
    return [(0, int(part), "") if part.isdigit() else (1, 0, part) for part in re.split(r"(\d+)", name.lower()) if part]


def _check_fps(name: str, fps: Any) -> float:
    return float(check_number(name, fps, 0.0, 10000.0, lo_open=True))


def _check_K(K: Any, where: str) -> np.ndarray | None:
    if K is None:
        return None
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise ValueError(f"{where}: K must be a finite (3, 3) matrix, got shape {K.shape}")
    return K


def read_rgb(path: Path, index: int) -> np.ndarray:
    """Image file -> (H, W, 3) uint8 RGB; CaptureSourceError naming the file and frame ``index`` when
    it is missing, undecodable or a PNG / JPEG cut short (no end marker)."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise CaptureSourceError(f"{path}: frame {index}: cannot read the file ({e.strerror or e})") from e
    for magic, end in _END_MARKERS:
        if data.startswith(magic) and end not in data[-_TRAILER_BYTES:]:
            raise CaptureSourceError(f"{path}: frame {index}: truncated image (no end marker)")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise CaptureSourceError(f"{path}: frame {index}: cannot decode the image (corrupt or not an image)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from the file header, or None when it cannot be read."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            return im.size
    except Exception:  # noqa: BLE001 - the header is informational; a bad file fails when its frame is read
        return None


class ImageSource:
    """One image file or a folder of images (png / jpg / jpeg / bmp, natural order of the names,
    not recursive). Frame i has t = i / fps (s); ``K`` (3, 3) px is given to every frame."""

    kind = "images"

    def __init__(self, path: str | Path, fps: float = 30.0, K: Any = None):
        self.path = Path(path)
        self.name = str(self.path)
        self.fps = _check_fps(f"{path}: fps", fps)
        self.K = _check_K(K, self.name)
        if self.path.is_dir():
            files = [p for p in self.path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
            self.files = sorted(files, key=lambda p: _natural_key(p.name))
            if not self.files:
                raise CaptureSourceError(f"{self.path}: no image files ({', '.join(IMAGE_SUFFIXES)}) in the folder")
        elif self.path.is_file():
            self.files = [self.path]
        else:
            raise CaptureSourceError(f"{self.path}: no such file or folder")

    def __len__(self) -> int:
        return len(self.files)

    def describe(self) -> dict[str, Any]:
        size = _image_size(self.files[0])
        return {"kind": self.kind, "path": str(self.path), "fps": self.fps, "frames": len(self.files),
                "width": size[0] if size else None, "height": size[1] if size else None,
                "files": [self.origin(p) for p in self.files]}

    def origin(self, path: Path) -> str:
        """An image's name relative to the source: its name in the folder, or the photo's file name."""
        return path.relative_to(self.path).as_posix() if self.path.is_dir() else path.name

    def __iter__(self) -> Iterator[Frame]:
        for i, path in enumerate(self.files):
            yield Frame(index=i, t=i / self.fps, rgb=read_rgb(path, i), K=self.K, name=str(path),
                        origin=self.origin(path))


class VideoSource:
    """A video file or a webcam (an int or a digit string: the camera index) through cv2.VideoCapture.

    Frames are converted BGR -> RGB. t (s) is the container's timestamp of the frame
    (CAP_PROP_POS_MSEC, shifted so frame 0 keeps its time) while those increase, else the previous
    t + 1 / fps (i / fps for a stream without timestamps). ``fps`` is CAP_PROP_FPS, or
    :data:`FALLBACK_FPS` when the source reports none. ``max_frames`` stops after that many frames.
    A frame of a file that fails to decode while a later one still does, a file without any
    decodable frame, and a webcam giving no frame raise CaptureSourceError naming the frame
    index; a file ending before the frame count its header announces (which may be an estimate)
    ends the stream with a logged warning.
    """

    def __init__(self, path_or_index: str | int | Path, K: Any = None, max_frames: int | None = None):
        if isinstance(path_or_index, str) and path_or_index.isdigit():
            path_or_index = int(path_or_index)
        self.camera = isinstance(path_or_index, int) and not isinstance(path_or_index, bool)
        if self.camera and not 0 <= path_or_index <= MAX_CAMERA_INDEX:  # OpenCV crashes on some (-1)
            raise CaptureSourceError(f"source={path_or_index}: a camera index must be 0-{MAX_CAMERA_INDEX}")
        self.source = path_or_index if self.camera else Path(path_or_index)
        self.kind = "webcam" if self.camera else "video"
        self.name = f"camera:{self.source}" if self.camera else str(self.source)
        self.K = _check_K(K, self.name)
        self.max_frames = None if max_frames is None else int(check_number(f"{self.name}: max_frames", max_frames, 1, integer=True))
        if not self.camera and not self.source.is_file():
            raise CaptureSourceError(f"{self.source}: no such video file")
        self._cap: cv2.VideoCapture | None = self._open()
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if math.isfinite(fps) and 0 < fps <= 10000 else FALLBACK_FPS
        count = self._cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self.frame_count = int(count) if not self.camera and math.isfinite(count) and count > 0 else None
        self.width = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)) or None
        self.height = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) or None

    def close(self) -> None:
        """Release the capture opened by the constructor if it was never iterated."""
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _open(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(self.source if self.camera else str(self.source))
        if not cap.isOpened():
            cap.release()
            what = "cannot open the camera" if self.camera else "cannot open the video (unsupported or corrupt file)"
            raise CaptureSourceError(f"{self.name}: {what}")
        return cap

    def describe(self) -> dict[str, Any]:
        frames = self.frame_count
        if frames is not None and self.max_frames is not None:
            frames = min(frames, self.max_frames)
        return {"kind": self.kind, "path": self.name, "fps": self.fps, "frames": frames,
                "width": self.width, "height": self.height}

    def __iter__(self) -> Iterator[Frame]:
        cap, self._cap = (self._cap if self._cap is not None else self._open()), None
        try:
            t_prev, offset, i = -math.inf, None, 0
            while self.max_frames is None or i < self.max_frames:
                ok, bgr = cap.read()
                if not ok or bgr is None:
                    if self.camera:
                        raise CaptureSourceError(f"{self.name}: frame {i}: the camera gave no frame (disconnected?)")
                    if cap.grab():  # a later frame still decodes: frame i is corrupt, not the end
                        raise CaptureSourceError(f"{self.name}: frame {i}: cannot decode the frame")
                    if i == 0:
                        raise CaptureSourceError(f"{self.name}: frame 0: the video holds no decodable frame")
                    if self.frame_count is not None and i < self.frame_count - 1:
                        log.warning("%s: the video ends after %d of the %d frames its header announces (truncated?)",
                                    self.name, i, self.frame_count)
                    return
                fallback = 0.0 if i == 0 else t_prev + 1.0 / self.fps
                ms = cap.get(cv2.CAP_PROP_POS_MSEC)
                t = fallback
                if math.isfinite(ms) and ms >= 0:
                    if offset is None:
                        offset = fallback - ms / 1000.0
                    if ms / 1000.0 + offset > t_prev:
                        t = ms / 1000.0 + offset
                if bgr.ndim == 2:
                    bgr = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
                rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                yield Frame(index=i, t=t, rgb=rgb, K=self.K, name=f"{self.name}#{i}",
                            origin=None if self.camera else self.source.name)
                t_prev, i = t, i + 1
        finally:
            cap.release()


def _is_identity(T: np.ndarray) -> bool:
    return bool(np.isfinite(T).all() and np.allclose(T, np.eye(4), atol=1e-6))


class DatasetSource:
    """The samples of a unified-format dataset (optionally one ``split``), ordered by ``sequence``
    then ``frame_index`` (nulls last, ties in table order); frame i has t = i / fps (s).

    Each frame carries the sample's ``K`` and, when the dataset says its depth is registered to the
    RGB image, the depth decoded to float32 mm (:func:`handkit.data.depth.load_depth_mm`). It says
    so when the depth encoding is mm (:data:`MM_DEPTH_ENCODINGS`), ``T_depth_to_color`` is the
    identity, ``K_depth`` equals ``K`` and the depth size (where recorded) is the image size;
    otherwise depth is None. ``name`` of a frame is its image path.
    """

    kind = "dataset"

    def __init__(self, root: str | Path, split: str | None = None, fps: float = 30.0):
        self.root = Path(root)
        self.name = str(self.root)
        self.split = split
        self.fps = _check_fps(f"{root}: fps", fps)
        self.ds = read_dataset(self.root)
        samples = self.ds.samples
        cols = {c: samples.column(c).to_pylist() for c in (
            "sample_id", "split", "sequence", "frame_index", "image_path", "image_width", "image_height",
            "depth_path", "depth_encoding", "depth_width", "depth_height")}
        K = column_array(samples, "samples", "K")
        K_depth = column_array(samples, "samples", "K_depth")
        T = column_array(samples, "samples", "T_depth_to_color")
        rows = [r for r in range(samples.num_rows) if split is None or cols["split"][r] == split]
        if not rows:
            splits = sorted(set(cols["split"]))
            raise CaptureSourceError(f"{self.root}: no samples" + ("" if split is None else f" in split {split!r} (splits: {splits})"))

        def order(r: int) -> tuple:
            seq, fi = cols["sequence"][r], cols["frame_index"][r]
            return (seq is None, seq or "", fi is None, fi if fi is not None else 0, r)

        self.rows = sorted(rows, key=order)
        self._cols = cols
        self._K = [None if not np.isfinite(K[r]).all() else K[r] for r in range(len(K))]
        self._registered = [self._depth_registered(r, K, K_depth, T) for r in range(len(K))]

    def _depth_registered(self, r: int, K: np.ndarray, K_depth: np.ndarray, T: np.ndarray) -> bool:
        c = self._cols
        if c["depth_path"][r] is None or c["depth_encoding"][r] not in MM_DEPTH_ENCODINGS:
            return False
        if not (_is_identity(T[r]) and np.isfinite(K[r]).all() and np.isfinite(K_depth[r]).all()
                and np.allclose(K[r], K_depth[r], rtol=0, atol=1e-6)):
            return False
        dw, dh = c["depth_width"][r], c["depth_height"][r]
        return (dw is None or dw == c["image_width"][r]) and (dh is None or dh == c["image_height"][r])

    def __len__(self) -> int:
        return len(self.rows)

    def describe(self) -> dict[str, Any]:
        sizes = {(self._cols["image_width"][r], self._cols["image_height"][r]) for r in self.rows}
        w, h = sizes.pop() if len(sizes) == 1 else (None, None)
        return {"kind": self.kind, "path": str(self.root), "fps": self.fps, "frames": len(self.rows),
                "width": w, "height": h, "split": self.split, "dataset": self.ds.manifest.get("dataset")}

    def __iter__(self) -> Iterator[Frame]:
        c = self._cols
        for i, r in enumerate(self.rows):
            try:
                path = self.ds.resolve(c["image_path"][r])
            except ValueError as e:
                raise CaptureSourceError(f"{self.root}: frame {i} (sample {c['sample_id'][r]!r}): {e}") from e
            rgb = read_rgb(path, i)
            depth = None
            if self._registered[r]:
                try:
                    dpath = self.ds.resolve(c["depth_path"][r])
                except ValueError as e:
                    raise CaptureSourceError(f"{self.root}: frame {i} (sample {c['sample_id'][r]!r}): {e}") from e
                d = load_depth_mm(dpath, c["depth_encoding"][r])
                if d is None:
                    raise CaptureSourceError(f"{dpath}: frame {i}: cannot read the depth image")
                if d.shape != rgb.shape[:2]:
                    raise CaptureSourceError(f"{dpath}: frame {i}: depth {d.shape} differs from the image {rgb.shape[:2]}")
                depth = d.astype(np.float32)
            yield Frame(index=i, t=i / self.fps, rgb=rgb, depth=depth, K=self._K[r], name=str(path),
                        origin=str(c["image_path"][r]))


#: RealSense colour formats read -> cv2 conversion to RGB (None: already RGB).
_BAG_COLOR_FORMATS = {"rgb8": None, "bgr8": cv2.COLOR_BGR2RGB, "rgba8": cv2.COLOR_RGBA2RGB, "bgra8": cv2.COLOR_BGRA2RGB}


def _import_realsense():
    try:
        import pyrealsense2 as rs
    except ImportError as e:
        raise ImportError("reading RealSense .bag files needs pyrealsense2: pip install pyrealsense2") from e
    return rs


class BagSource:
    """A RealSense ``.bag`` recording (pyrealsense2, imported here), played back not in real time.

    Depth is aligned to the colour stream (``rs.align``) and converted to float32 mm with the
    device's depth scale; K (3, 3) px comes from the colour stream profile's intrinsics; t (s) is
    the colour frame's timestamp relative to the first frame; ``fps`` the colour stream's rate. A
    bag without a depth stream gives depth None.
    """

    kind = "bag"

    def __init__(self, path: str | Path):
        self.rs = _import_realsense()
        self.path = Path(path)
        self.name = str(self.path)
        if not self.path.is_file():
            raise CaptureSourceError(f"{self.path}: no such .bag file")
        pipeline, profile = self._start()
        try:
            color = profile.get_stream(self.rs.stream.color).as_video_stream_profile()
            self.fps = float(color.fps())
            self.width, self.height = color.width(), color.height()
        finally:
            pipeline.stop()

    def _start(self):
        rs = self.rs
        pipeline, config = rs.pipeline(), rs.config()
        try:
            rs.config.enable_device_from_file(config, str(self.path), repeat_playback=False)
            profile = pipeline.start(config)
        except RuntimeError as e:
            raise CaptureSourceError(f"{self.path}: cannot open the RealSense recording ({e})") from e
        streams = {s.stream_type() for s in profile.get_streams()}
        if rs.stream.color not in streams:
            pipeline.stop()
            raise CaptureSourceError(f"{self.path}: the recording has no colour stream")
        profile.get_device().as_playback().set_real_time(False)
        return pipeline, profile

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "path": str(self.path), "fps": self.fps, "frames": None,
                "width": self.width, "height": self.height}

    def __iter__(self) -> Iterator[Frame]:
        rs = self.rs
        pipeline, profile = self._start()
        try:
            has_depth = rs.stream.depth in {s.stream_type() for s in profile.get_streams()}
            scale_mm = profile.get_device().first_depth_sensor().get_depth_scale() * 1000.0 if has_depth else None
            align = rs.align(rs.stream.color) if has_depth else None
            t0, i = None, 0
            while True:
                ok, frames = pipeline.try_wait_for_frames(1000)
                if not ok:
                    return
                try:
                    if align is not None:
                        frames = align.process(frames)
                    color = frames.get_color_frame()
                    if not color:
                        continue
                    fmt = str(color.get_profile().format()).split(".")[-1]
                    if fmt not in _BAG_COLOR_FORMATS:
                        raise CaptureSourceError(f"{self.path}: frame {i}: unsupported colour format {fmt!r}")
                    img = np.asanyarray(color.get_data()).copy()
                    code = _BAG_COLOR_FORMATS[fmt]
                    rgb = img if code is None else cv2.cvtColor(img, code)
                    intr = color.get_profile().as_video_stream_profile().get_intrinsics()
                    K = np.array([[intr.fx, 0, intr.ppx], [0, intr.fy, intr.ppy], [0, 0, 1]], np.float64)
                    depth = None
                    if has_depth:
                        d = frames.get_depth_frame()
                        if d:
                            depth = (np.asanyarray(d.get_data()).astype(np.float32) * scale_mm)
                except RuntimeError as e:
                    raise CaptureSourceError(f"{self.path}: frame {i}: {e}") from e
                ts = color.get_timestamp() / 1000.0
                t0 = ts if t0 is None else t0
                yield Frame(index=i, t=ts - t0, rgb=rgb, depth=depth, K=K, name=f"{self.path}#{i}",
                            origin=self.path.name)
                i += 1
        finally:
            pipeline.stop()


def open_source(spec: str | int | Path, **kwargs: Any):
    """The source for ``spec``: an int or digit string -> webcam (:class:`VideoSource`); a folder
    with ``manifest.json`` -> :class:`DatasetSource`; another folder -> :class:`ImageSource`;
    ``*.bag`` -> :class:`BagSource`; an image file (:data:`IMAGE_SUFFIXES`) -> ImageSource; any
    other file -> VideoSource. ``kwargs`` go to the chosen class."""
    if isinstance(spec, int) and not isinstance(spec, bool) or isinstance(spec, str) and spec.isdigit():
        return VideoSource(int(spec), **kwargs)
    path = Path(spec)
    if path.is_dir():
        return DatasetSource(path, **kwargs) if (path / "manifest.json").is_file() else ImageSource(path, **kwargs)
    if not path.exists():
        raise CaptureSourceError(f"{path}: no such file or folder (nor a camera index)")
    if path.suffix.lower() == ".bag":
        return BagSource(path, **kwargs)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return ImageSource(path, **kwargs)
    return VideoSource(path, **kwargs)
