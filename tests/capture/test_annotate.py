"""Annotated output: drawing a frame's hands, and the video / PNG-folder writer behind the output guard."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from handkit.capture.annotate import AnnotatedWriter, draw_frame
from handkit.capture.types import Frame, HandDetection
from handkit.outputs import LEDGER, MARKER, OutputError


def _frame(w: int = 64, h: int = 48, index: int = 0) -> Frame:
    return Frame(index=index, t=index / 30.0, rgb=np.full((h, w, 3), 40, np.uint8), name=f"test#{index}")


def _hand(side: str = "right") -> HandDetection:
    kp = np.stack([np.linspace(100, 140, 21), np.linspace(60, 120, 21)], axis=1)
    kp[5] = np.nan
    return HandDetection(box=np.array([90.0, 50, 150, 130]), side=side, score=0.9, kp2d=kp,
                         kp3d_rel=np.zeros((21, 3)), gesture="5")


def _read_video(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames


def test_draw_frame_draws_hands_and_overlay():
    frame = _frame(320, 240, index=7)
    out = draw_frame(frame, [("right", _hand(), "5"), ("left", _hand("left"), None)], fps=29.5)
    assert out.shape == (240, 320, 3) and out.dtype == np.uint8
    assert (frame.rgb == 40).all()  # the frame itself is untouched
    right_rgb = (255, 90, 0)  # viz.SIDE_COLORS["right"] is BGR (0, 90, 255)
    assert (out == right_rgb).all(axis=-1).any()
    assert (out[:20, :120] != 40).any()  # frame counter / fps overlay
    no_box = HandDetection(box=np.full(4, np.nan), side="unknown", score=0.5, kp2d=_hand().kp2d, kp3d_rel=np.zeros((21, 3)))
    assert draw_frame(frame, [("unknown", no_box, None)]).shape == (240, 320, 3)


@pytest.mark.parametrize("suffix", [".mp4", ".avi"])
def test_video_writer_round_trip(tmp_path, suffix):
    out = tmp_path / f"annotated{suffix}"
    with AnnotatedWriter(out, fps=30.0) as writer:
        for i in range(5):
            writer.write(draw_frame(_frame(index=i), [("right", _hand(), None)]))
    frames = _read_video(out)
    assert len(frames) == 5 and frames[0].shape == (48, 64, 3)
    assert out.name in json.loads((tmp_path / LEDGER).read_text())
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([out.name, LEDGER])  # no temporary left
    with AnnotatedWriter(out, fps=30.0) as writer:  # its own earlier output may be replaced
        writer.write(_frame().rgb)
    assert len(_read_video(out)) == 1


def test_video_pads_odd_sizes_and_letterboxes_other_sizes(tmp_path):
    out = tmp_path / "a.mp4"
    with AnnotatedWriter(out, fps=10.0) as writer:
        writer.write(_frame(65, 49).rgb)
        writer.write(_frame(130, 40).rgb)
    frames = _read_video(out)
    assert len(frames) == 2 and frames[0].shape == (50, 66, 3) and frames[1].shape == (50, 66, 3)


def test_png_folder_writer(tmp_path):
    out = tmp_path / "frames"
    images = [draw_frame(_frame(index=i), [("left", _hand("left"), "fist")]) for i in range(3)]
    with AnnotatedWriter(out, fps=30.0) as writer:
        for img in images:
            writer.write(img)
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "000000.png", "000001.png", "000002.png"])
    back = cv2.cvtColor(cv2.imread(str(out / "000002.png")), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, images[2])
    with AnnotatedWriter(out, fps=30.0) as writer:  # replaces its own folder
        writer.write(images[0])
    assert len(list(out.glob("*.png"))) == 1


def test_refuses_foreign_outputs_and_inputs(tmp_path):
    foreign = tmp_path / "holiday.mp4"
    foreign.write_bytes(b"someone's video")
    with pytest.raises(OutputError, match="no handkit tool wrote it"):
        AnnotatedWriter(foreign, fps=30.0)
    assert foreign.read_bytes() == b"someone's video"
    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / "me.png").write_bytes(b"x")
    with pytest.raises(OutputError, match="--force"):
        AnnotatedWriter(folder, fps=30.0)
    with pytest.raises(OutputError, match="inside the input"):
        AnnotatedWriter(folder / "out.mp4", fps=30.0, inputs=[folder], force=True)
    with AnnotatedWriter(foreign, fps=30.0, force=True) as writer:
        writer.write(_frame().rgb)
    assert len(_read_video(foreign)) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([foreign.name, folder.name, LEDGER])
    with pytest.raises(ValueError, match="fps"):
        AnnotatedWriter(tmp_path / "b.mp4", fps=float("nan"))


@pytest.mark.parametrize("name", ["partial.mp4", "partial"])
def test_error_inside_the_block_keeps_what_was_written(tmp_path, name):
    out = tmp_path / name
    with pytest.raises(RuntimeError, match="backend failed"), AnnotatedWriter(out, fps=30.0) as writer:
        for i in range(3):
            writer.write(_frame(index=i).rgb)
        raise RuntimeError("backend failed")
    n = len(_read_video(out)) if out.suffix else len(list(out.glob("*.png")))
    assert n == 3


def test_nothing_written_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), AnnotatedWriter(tmp_path / "a.mp4", fps=30.0):
        raise RuntimeError("source failed")
    with pytest.raises(ValueError, match="no frame was written"), AnnotatedWriter(tmp_path / "frames", fps=30.0):
        pass
    assert list(tmp_path.iterdir()) == []
