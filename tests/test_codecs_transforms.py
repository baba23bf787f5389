import albumentations as A
import cv2
import numpy as np
import pytest
import torch

from handkit.codecs.heatmap import decode_heatmap_peaks, encode_heatmaps
from handkit.codecs.heatmap_grid import to_heatmap_coords
from handkit.data.augment import AugmentConfig, apply_pipeline, build_pipeline
from handkit.data.transforms import crop_hand, invert_affine, warp_points


def test_gaussian_heatmap_peak_location_and_invalid_joints():
    # stride 1: heatmap px = input px
    maps = encode_heatmaps(torch.tensor([[[3.0, 5.0], [1.0, 1.0]]]), torch.tensor([[True, False]]), (8, 10), 1,
                           sigma=1.0)[0].numpy()
    assert maps.shape == (2, 8, 10)
    assert np.unravel_index(maps[0].argmax(), maps[0].shape) == (5, 3)
    assert maps[0, 5, 3] == 1.0 and np.isclose(maps[0, 5, 4], np.exp(-0.5))
    assert not maps[1].any()


@pytest.mark.parametrize("sigma", [1.0, 2.0])
def test_peak_decode_gives_back_the_encoded_keypoints(sigma):
    # a 64 px crop, 16x16 heatmaps (stride 4): the encoded target decodes to the label to float rounding
    # wherever its peak cell is not on the map's border (there the offset is 0: within half a cell)
    kp = torch.rand(8, 21, 2, generator=torch.Generator().manual_seed(0)) * 63
    vis = torch.ones(8, 21, dtype=torch.bool)
    uv, peak = decode_heatmap_peaks(encode_heatmaps(kp, vis, (16, 16), 4, sigma), 4)
    cell = to_heatmap_coords(kp, 4).round()
    inner = ((cell > 0) & (cell < 15)).all(-1)
    assert inner.float().mean() > 0.7
    assert (uv - kp)[inner].abs().max() < 1e-3
    assert (uv - kp)[~inner].abs().max() <= 0.5 * 4 + 1e-4
    assert peak.max() <= 1.0 and peak.min() > np.exp(-0.5 / sigma**2) - 1e-6  # within half a cell of a Gaussian's top


def test_peak_decode_of_flat_or_negative_maps_is_the_argmax_cell():
    maps = torch.zeros(1, 2, 8, 8)
    maps[0, 0, 3, 5] = 0.5  # a lone cell: symmetric (floored) neighbours, no offset
    maps[0, 1] = -1.0  # below the floor everywhere: no curvature, no offset
    maps[0, 1, 6, 2] = -0.2
    uv, peak = decode_heatmap_peaks(maps, 1)
    assert torch.allclose(uv[0, 0], torch.tensor([5.0, 3.0])) and torch.allclose(uv[0, 1], torch.tensor([2.0, 6.0]))
    assert torch.allclose(peak, torch.tensor([[0.5, -0.2]]))


def _blob(size: int, xy: np.ndarray, sigma: float = 2.0) -> np.ndarray:
    yy, xx = np.mgrid[0:size, 0:size]
    img = np.zeros((size, size, 3), np.uint8)
    img[..., 0] = (255 * np.exp(-((xx - xy[0]) ** 2 + (yy - xy[1]) ** 2) / (2 * sigma**2))).astype(np.uint8)
    return img


def _centroid(channel: np.ndarray) -> np.ndarray:
    yy, xx = np.mgrid[0:channel.shape[0], 0:channel.shape[1]]
    w = channel.astype(np.float64) / channel.sum()
    return np.array([(w * xx).sum(), (w * yy).sum()])


def test_augmented_keypoints_follow_the_image():
    # zoom in / out and shift: each keypoint stays one keypoint and lands on the moved pixels (a reflecting
    # border made albumentations return a copy per reflected tile, which scrambled the 2D joints)
    pipe = build_pipeline(AugmentConfig(hflip=0.5, scale=0.25, shift=0.1, color_jitter=0, noise=0, blur=0))
    rng = np.random.default_rng(0)
    for _ in range(40):
        xy = rng.uniform(20, 44, 2)
        out, _ = apply_pipeline(pipe, _blob(64, xy), np.array([xy, [np.nan, np.nan]]))
        assert out["keypoints"].shape == (2, 2) and np.isnan(out["keypoints"][1]).all()
        assert np.abs(out["keypoints"][0] - _centroid(out["image"][..., 0])).max() < 0.1


def test_a_pipeline_that_multiplies_keypoints_is_refused():
    reflecting = A.Compose([A.Affine(scale=(0.8, 0.8), border_mode=cv2.BORDER_REFLECT_101, p=1.0)],
                           keypoint_params=A.KeypointParams(format="xy", remove_invisible=False))
    with pytest.raises(ValueError, match="returned .* keypoints for 1"):
        apply_pipeline(reflecting, np.zeros((32, 32, 3), np.uint8), np.array([[10.0, 12.0]]))


def test_invert_affine_undoes_a_crop_and_its_mirror():
    a = np.array([[-0.6, 0.0, 50.0], [0.0, 0.6, -7.0]])
    pts = np.array([[3.0, 4.0], [100.0, 20.0]])
    assert np.allclose(warp_points(invert_affine(a), warp_points(a, pts)), pts)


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
