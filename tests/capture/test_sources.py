"""Frame sources: image folders, videos, datasets, the spec dispatch and their errors."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from handkit.capture.sources import (
    BagSource,
    CaptureSourceError,
    DatasetSource,
    ImageSource,
    VideoSource,
    open_source,
)
from handkit.data.schema import atomic_dataset_dir, make_manifest, table_from_records, write_tables

K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])


def _image(value: int, w: int = 64, h: int = 48) -> np.ndarray:
    """BGR image whose blue channel is ``value`` (red 0, green a ramp)."""
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = value
    img[..., 1] = np.arange(w, dtype=np.uint8)[None, :]
    return img


def _write_video(path: Path, codec: str, n: int, size=(64, 48), fps: float = 25.0, seed: int | None = None) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), fps, size)
    assert writer.isOpened(), codec
    rng = np.random.default_rng(seed)
    for i in range(n):
        img = rng.integers(0, 255, (size[1], size[0], 3), np.uint8) if seed is not None else _image(200, *size)
        writer.write(img)
    writer.release()


def test_image_folder_natural_order_times_and_header(tmp_path):
    for name, value in (("f10.png", 30), ("f2.png", 20), ("f1.jpg", 10)):
        cv2.imwrite(str(tmp_path / name), _image(value))
    (tmp_path / "notes.txt").write_text("not an image")
    src = ImageSource(tmp_path, fps=10.0, K=K)
    frames = list(src)
    assert [Path(f.name).name for f in frames] == ["f1.jpg", "f2.png", "f10.png"]
    assert [f.origin for f in frames] == ["f1.jpg", "f2.png", "f10.png"]  # relative to the folder
    assert [f.index for f in frames] == [0, 1, 2]
    assert [f.t for f in frames] == pytest.approx([0.0, 0.1, 0.2])
    assert frames[1].rgb.shape == (48, 64, 3) and frames[1].rgb[0, 0, 2] == 20 and frames[1].rgb[0, 0, 0] == 0  # BGR -> RGB
    assert np.array_equal(frames[0].K, K) and frames[0].depth is None
    assert src.describe() == {"kind": "images", "path": str(tmp_path), "fps": 10.0, "frames": 3, "width": 64, "height": 48,
                              "files": ["f1.jpg", "f2.png", "f10.png"]}
    assert [f.origin for f in ImageSource(tmp_path / "f2.png")] == ["f2.png"]
    assert len(list(src)) == 3  # iterates again


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_truncated_image_in_folder_yields_frames_before_then_names_it(tmp_path, suffix):
    for i in (1, 2, 3):
        cv2.imwrite(str(tmp_path / f"{i}{suffix}"), np.random.default_rng(i).integers(0, 255, (48, 64, 3), np.uint8))
    bad = tmp_path / f"2{suffix}"
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])
    seen = []
    with pytest.raises(CaptureSourceError, match=rf"2\{suffix}: frame 1: "):
        for frame in ImageSource(tmp_path):
            seen.append(Path(frame.name).name)
    assert seen == [f"1{suffix}"]


def test_image_source_errors(tmp_path):
    with pytest.raises(CaptureSourceError, match="no image files"):
        ImageSource(tmp_path)
    with pytest.raises(CaptureSourceError, match="no such file"):
        ImageSource(tmp_path / "missing.png")
    cv2.imwrite(str(tmp_path / "a.png"), _image(1))
    with pytest.raises(ValueError, match="fps"):
        ImageSource(tmp_path, fps=0)
    with pytest.raises(ValueError, match="K must be"):
        ImageSource(tmp_path, K=np.eye(2))


@pytest.mark.parametrize(("suffix", "codec"), [(".mp4", "mp4v"), (".avi", "MJPG")])
def test_video_round_trip(tmp_path, suffix, codec):
    path = tmp_path / f"clip{suffix}"
    _write_video(path, codec, 7)
    src = VideoSource(str(path), K=K)
    assert src.describe() == {"kind": "video", "path": str(path), "fps": 25.0, "frames": 7, "width": 64, "height": 48}
    frames = list(src)
    assert len(frames) == 7
    assert all(f.rgb.shape == (48, 64, 3) for f in frames)
    assert [f.t for f in frames] == pytest.approx([i / 25.0 for i in range(7)], abs=1e-6)
    assert frames[3].name == f"{path}#3" and np.array_equal(frames[3].K, K)
    assert frames[0].rgb[..., 2].mean() > 150 and frames[0].rgb[..., 0].mean() < 60  # blue stays blue (RGB order)
    assert len(list(VideoSource(path, max_frames=3))) == 3
    assert len(list(open_source(str(path)))) == 7


def test_unopenable_video_names_the_path(tmp_path):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video" * 50)
    with pytest.raises(CaptureSourceError, match=str(junk)):
        VideoSource(junk)
    with pytest.raises(CaptureSourceError, match="no such video file"):
        VideoSource(tmp_path / "missing.mp4")
    with pytest.raises(CaptureSourceError, match="no such file or folder"):
        open_source(str(tmp_path / "missing.mp4"))


def test_corrupt_frame_mid_video_names_its_index(tmp_path):
    path = tmp_path / "clip.mp4"
    _write_video(path, "mp4v", 20, seed=0)
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 2000] = np.random.default_rng(1).integers(0, 255, 2000, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))
    seen = []
    with pytest.raises(CaptureSourceError, match=r"clip\.mp4: frame (\d+): cannot decode") as info:
        for frame in VideoSource(path):
            seen.append(frame.index)
    assert 0 < len(seen) < 19 and f"frame {len(seen)}:" in str(info.value)
    assert seen == list(range(len(seen)))


def test_video_without_a_decodable_frame_is_an_error(tmp_path):
    path = tmp_path / "cut.avi"
    _write_video(path, "MJPG", 5)
    data = path.read_bytes()
    path.write_bytes(data[: data.find(b"movi") + 4])  # header kept, frame data cut
    with pytest.raises(CaptureSourceError, match=r"cut\.avi: frame 0: the video holds no decodable frame"):
        list(VideoSource(path))


def test_open_source_dispatch(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), _image(5))
    assert isinstance(open_source(str(tmp_path)), ImageSource)
    assert isinstance(open_source(tmp_path / "a.png"), ImageSource)
    assert isinstance(open_source(str(tmp_path), fps=5.0), ImageSource)
    with pytest.raises(CaptureSourceError, match="camera:99"):
        open_source("99")  # no such camera


def _dataset(root: Path, tmp: Path) -> Path:
    images = tmp / "src"
    (images / "img").mkdir(parents=True)
    (images / "depth").mkdir()
    rows = []
    depth = np.full((48, 64), 700, np.uint16)
    depth[0, 0] = 0
    T_off = np.eye(4)
    T_off[0, 3] = 25.0
    specs = [  # sample, split, sequence, frame_index, depth: registered / extrinsic / none
        ("s3", "test", "b", 0, "none"),
        ("s2", "test", "a", 5, "extrinsic"),
        ("s1", "test", "a", 1, "registered"),
        ("s0", "train", "a", 0, "registered"),
    ]
    for sid, split, seq, fi, dep in specs:
        cv2.imwrite(str(images / "img" / f"{sid}.png"), _image(int(sid[1]) * 10))
        cv2.imwrite(str(images / "depth" / f"{sid}.png"), depth)
        row = {"sample_id": sid, "dataset": "tiny", "split": split, "sequence": seq, "frame_index": fi,
               "image_path": f"img/{sid}.png", "image_width": 64, "image_height": 48, "K": K}
        if dep != "none":
            row |= {"depth_path": f"depth/{sid}.png", "depth_encoding": "uint16_mm", "depth_width": 64,
                    "depth_height": 48, "K_depth": K, "T_depth_to_color": np.eye(4) if dep == "registered" else T_off}
        rows.append(row)
    samples = table_from_records("samples", rows)
    with atomic_dataset_dir(root) as out:
        write_tables(out, make_manifest("tiny", samples, image_root=str(images)), samples,
                     table_from_records("instances", []))
    return root


def test_dataset_source_order_depth_and_split(tmp_path):
    root = _dataset(tmp_path / "ds", tmp_path)
    src = open_source(str(root), split="test", fps=10.0)
    assert isinstance(src, DatasetSource)
    frames = list(src)
    assert [Path(f.name).stem for f in frames] == ["s1", "s2", "s3"]  # sequence a (frames 1, 5), then b
    assert [f.t for f in frames] == pytest.approx([0.0, 0.1, 0.2])
    assert frames[0].rgb[0, 0, 2] == 10
    assert frames[0].depth.dtype == np.float32 and frames[0].depth[1, 1] == 700 and frames[0].depth[0, 0] == 0
    assert frames[1].depth is None  # depth camera offset from the colour camera: not registered
    assert frames[2].depth is None
    assert all(np.array_equal(f.K, K) for f in frames)
    header = src.describe()
    assert header["frames"] == 3 and (header["width"], header["height"]) == (64, 48) and header["fps"] == 10.0
    assert len(DatasetSource(root)) == 4
    with pytest.raises(CaptureSourceError, match="no samples in split 'val'"):
        DatasetSource(root, split="val")


def test_dataset_source_names_an_unreadable_image(tmp_path):
    root = _dataset(tmp_path / "ds", tmp_path)
    (tmp_path / "src" / "img" / "s2.png").write_bytes(b"\x89PNG broken")
    seen = []
    with pytest.raises(CaptureSourceError, match=r"s2\.png: frame 1: "):
        for frame in DatasetSource(root, split="test"):
            seen.append(frame.index)
    assert seen == [0]


def test_bag_source_needs_pyrealsense2(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    with pytest.raises(ImportError, match="pip install pyrealsense2"):
        BagSource(tmp_path / "x.bag")


def test_bag_source_missing_file(tmp_path):
    pytest.importorskip("pyrealsense2")
    with pytest.raises(CaptureSourceError, match="no such .bag file"):
        BagSource(tmp_path / "missing.bag")


@pytest.mark.parametrize("spec", [-1, "-1", 1024])
def test_a_camera_index_out_of_range_is_refused_before_opencv_sees_it(spec):
    from handkit.capture.sources import open_source

    with pytest.raises(CaptureSourceError, match=r"(camera index must be 0-1023|-1: no such)"):
        open_source(spec)
