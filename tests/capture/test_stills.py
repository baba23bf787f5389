"""Photos as photos: one image or a folder of images is captured as unrelated stills."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handkit.capture.pipeline import stills_settings
from handkit.capture.sources import ImageSource, VideoSource

SETTINGS = {
    "stills": "auto",
    "tracker": {"iou_gate": 0.1, "min_hits": 2, "max_misses": 5, "swap_iou": 0.5},
    "filter": {"min_cutoff_hz": 1.0, "beta": 0.05, "d_cutoff_hz": 1.0},
    "backends": {"mediapipe": {"static_image_mode": False, "max_num_hands": 2}, "handkit": {"detector": "d.onnx"}},
}


@pytest.fixture
def photos(tmp_path):
    for name in ("b.png", "a.jpg"):
        cv2.imwrite(str(tmp_path / name), np.full((24, 32, 3), 90, np.uint8))
    return tmp_path


def test_a_folder_of_photos_gets_the_stills_settings(photos):
    out = stills_settings(SETTINGS, ImageSource(photos))
    assert out["tracker"] == {"iou_gate": 0.1, "min_hits": 1, "max_misses": 1, "swap_iou": 0.5}
    assert out["filter"] is None
    assert out["backends"]["mediapipe"] == {"static_image_mode": True, "max_num_hands": 2}
    assert out["backends"]["handkit"] == SETTINGS["backends"]["handkit"]
    assert SETTINGS["tracker"]["min_hits"] == 2 and SETTINGS["backends"]["mediapipe"]["static_image_mode"] is False
    single = stills_settings(SETTINGS, ImageSource(photos / "a.jpg"))
    assert single["tracker"]["min_hits"] == 1


def test_videos_stay_videos_unless_forced(photos, tmp_path):
    video = tmp_path / "v.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (32, 24))
    for _ in range(3):
        writer.write(np.full((24, 32, 3), 90, np.uint8))
    writer.release()
    source = VideoSource(video)
    assert stills_settings(SETTINGS, source) is None
    assert stills_settings({**SETTINGS, "stills": True}, source)["filter"] is None
    assert stills_settings({**SETTINGS, "stills": False}, ImageSource(photos)) is None
    with pytest.raises(ValueError, match="stills"):
        stills_settings({**SETTINGS, "stills": "sometimes"}, source)


def test_hands_found_but_no_record_written_names_the_cause():
    from handkit.cli.capture import no_records_cause

    base = {"detections": 3, "records": {"left": 0, "right": 0}, "unconfirmed": 3, "no_wrist": 0}
    why = no_records_cause(base, SETTINGS)
    assert "3 detections were not confirmed by the tracker (tracker.min_hits=2" in why and "stills=true" in why
    assert "no absolute wrist" in no_records_cause({**base, "unconfirmed": 0, "no_wrist": 3}, SETTINGS)
    assert no_records_cause({**base, "records": {"left": 1, "right": 0}}, SETTINGS) is None
    assert no_records_cause({**base, "detections": 0}, SETTINGS) is None
