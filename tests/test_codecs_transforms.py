import numpy as np
import torch

from handkit.codecs.heatmap import encode_heatmaps, to_heatmap_coords
from handkit.data.transforms import AugmentConfig, apply_pipeline, build_pipeline, crop_hand


def test_gaussian_heatmap_peak_location_and_invalid_joints():
    # stride 1: heatmap px = input px
    maps = encode_heatmaps(torch.tensor([[[3.0, 5.0], [1.0, 1.0]]]), torch.tensor([[True, False]]), (8, 10), 1,
                           sigma=1.0)[0].numpy()
    assert maps.shape == (2, 8, 10)
    assert np.unravel_index(maps[0].argmax(), maps[0].shape) == (5, 3)
    assert maps[0, 5, 3] == 1.0 and np.isclose(maps[0, 5, 4], np.exp(-0.5))
    assert not maps[1].any()


def test_heatmap_coords_pixel_centre_convention():
    # input pixels 0..3 (centres) pool into heatmap pixel 0 of stride 4; its centre is input 1.5
    assert np.allclose(to_heatmap_coords(np.array([[1.5, 5.5]]), 4), [[0.0, 1.0]])


def test_crop_maps_keypoints_onto_drawn_pixels():
    img = np.zeros((100, 120, 3), np.uint8)
    img[40, 70] = 255  # a dot at x=70, y=40
    crop, kp, _ = crop_hand(img, np.array([[70.0, 40.0]]), np.array([50, 20, 90, 60]), out_size=80, enlarge=1.0)
    # box side 40 px -> 80 px: scale 2, the dot covers crop pixels around (2*(70.5-50)-0.5, 2*(40.5-20)-0.5)
    assert np.allclose(kp, [[40.5, 40.5]])
    ys, xs = np.nonzero(crop[..., 0] > 60)
    assert np.isclose(xs.mean(), 40.5, atol=0.5) and np.isclose(ys.mean(), 40.5, atol=0.5)


def test_horizontal_flip_is_reported_and_mirrors_keypoints():
    pipe = build_pipeline(AugmentConfig(hflip=1.0, scale=0, shift=0, color_jitter=0, noise=0, blur=0))
    img = np.zeros((10, 20, 3), np.uint8)
    out, flipped = apply_pipeline(pipe, img, np.array([[2.0, 3.0], [np.nan, np.nan]]))
    assert flipped
    assert np.allclose(out["keypoints"][0], [17.0, 3.0]) and np.isnan(out["keypoints"][1]).all()
    out, flipped = apply_pipeline(build_pipeline(None), img, np.array([[2.0, 3.0]]))
    assert not flipped and np.allclose(out["keypoints"], [[2.0, 3.0]])


def test_depth_decoding_uint16_and_rhd_rule(tmp_path):
    import cv2

    from handkit.data.depth import load_depth_mm

    mm = np.array([[0, 1234], [65535, 7]], np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), mm)
    assert np.array_equal(load_depth_mm(tmp_path / "d.png", "uint16_mm"), mm)
    # RHD: depth_m = (R * 256 + G) / 65535 * 5; cv2 writes BGR
    r, g = 100, 37
    rgb8 = np.zeros((1, 1, 3), np.uint8)
    rgb8[0, 0] = (0, g, r)
    cv2.imwrite(str(tmp_path / "rhd.png"), rgb8)
    assert np.isclose(load_depth_mm(tmp_path / "rhd.png", "rhd_rg8_5m")[0, 0], (r * 256 + g) / 65535 * 5000)
    assert load_depth_mm(tmp_path / "missing.png", "uint16_mm") is None


def test_flip_moves_boxes_with_keypoints():
    pipe = build_pipeline(AugmentConfig(hflip=1.0, scale=0, shift=0, color_jitter=0, noise=0, blur=0), boxes=True)
    img = np.zeros((10, 20, 3), np.uint8)
    out, flipped = apply_pipeline(pipe, img, np.array([[2.0, 3.0]]), bboxes=np.array([[1.0, 2.0, 5.0, 6.0]]), box_labels=[0])
    assert flipped
    assert np.allclose(out["bboxes"], [[15.0, 2.0, 19.0, 6.0]], atol=1e-4)  # box edges: x -> W - x
    assert np.allclose(out["keypoints"], [[17.0, 3.0]])  # pixel centres: x -> W - 1 - x
