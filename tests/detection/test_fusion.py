"""RGB-D early fusion variants (SPEC §3) against hand-computed pixels."""

import numpy as np
import pytest

from handkit.data.fusion import FUSION_MODES, RGBDFusion, inverted_depth

# 2x3 image: orange, red, grey / blue, dull red, near-black
RGB = np.array(
    [[[255, 128, 0], [255, 0, 0], [128, 128, 128]], [[0, 0, 255], [100, 50, 50], [7, 8, 9]]], np.uint8
)
# range 500..1500 mm: D' = 255 - rint(0.255 (D - 500)); 716 -> 200, 700 -> 204, 1100 -> 102,
# 2000 (beyond d_max) -> 0, 300 (before d_min) -> 255, 0 invalid -> 0 ("far") / 255 ("near")
DEPTH = np.array([[716, 700, 1100], [2000, 300, 0]], np.float64)
D_FAR = np.array([[200, 204, 102], [0, 255, 0]], np.uint8)

EXPECTED = {
    "rgb": RGB,
    "depth": np.repeat(D_FAR[..., None], 3, axis=2),
    # (c + d + 1) // 2
    "fusion1": np.array(
        [[[228, 164, 100], [230, 102, 102], [115, 115, 115]], [[0, 0, 128], [178, 153, 153], [4, 4, 5]]],
        np.uint8,
    ),
    "fusion2": np.array(
        [[[200, 128, 0], [204, 0, 0], [102, 128, 128]], [[0, 0, 255], [255, 50, 50], [0, 8, 9]]], np.uint8
    ),
    # same hue and saturation, max channel = D': orange h=30deg s=1 -> (V, V/2, 0); grey -> (V, V, V);
    # (100, 50, 50): s = 128/255, h = 0 -> (V, V (1 - s), V (1 - s)) = (255, 127, 127)
    "fusion3": np.array(
        [[[200, 100, 0], [204, 0, 0], [102, 102, 102]], [[0, 0, 0], [255, 127, 127], [0, 0, 0]]], np.uint8
    ),
}


def test_inverted_depth_range_and_invalid_policies():
    np.testing.assert_array_equal(inverted_depth(DEPTH, 500, 1500, "far"), D_FAR)
    near = D_FAR.copy()
    near[1, 2] = 255
    np.testing.assert_array_equal(inverted_depth(DEPTH, 500, 1500, "near"), near)
    nan_depth = np.array([[np.nan, 1500.0]])
    np.testing.assert_array_equal(inverted_depth(nan_depth, 500, 1500, "far"), [[0, 0]])
    np.testing.assert_array_equal(inverted_depth(nan_depth, 500, 1500, "near"), [[255, 0]])


@pytest.mark.parametrize("mode", FUSION_MODES)
def test_fusion_modes_hand_computed(mode):
    out = RGBDFusion(mode, d_min=500, d_max=1500, invalid="far")(RGB, DEPTH)
    assert out.dtype == np.uint8 and out.shape == (2, 3, 3)
    np.testing.assert_array_equal(out, EXPECTED[mode])


def test_fusion_bad_input_raises():
    with pytest.raises(ValueError, match="fusion mode"):
        RGBDFusion("hsv4")
    with pytest.raises(ValueError, match="d_min < d_max"):
        RGBDFusion("depth", d_min=1000, d_max=500)
    with pytest.raises(ValueError, match="invalid-depth policy"):
        RGBDFusion("depth", invalid="zero")
    with pytest.raises(ValueError, match="needs a depth image"):
        RGBDFusion("fusion1")(RGB, None)
    with pytest.raises(ValueError, match="depth shape"):
        RGBDFusion("fusion2")(RGB, DEPTH[:1])
    with pytest.raises(ValueError, match="uint8"):
        RGBDFusion("rgb")(RGB.astype(np.float32), None)
    assert RGBDFusion("rgb")(RGB, None) is RGB
