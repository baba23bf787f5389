"""Pose3DDataModule items: crops, 2D joints and 3D targets agree with the tables; side handling."""

import numpy as np
import pytest
import torch

from handkit.codecs.heatmap import encode_heatmaps
from handkit.data.datamodule import Pose3DDataModule
from handkit.data.schema import read_dataset
from handkit.skeleton import REFERENCE_BONES, ROOT_JOINTS, SIDES


def _module(root, **kw):
    args = {"root": str(root), "batch_size": 4, "input_size": 32, "crop_enlarge": 1.2, "augment": None}
    args.update(kw)
    dm = Pose3DDataModule(**args)
    dm.setup()
    return dm


def test_items_match_tables_and_targets_are_normalised(synth_crops):
    dm = _module(synth_crops, canonical_side=None)
    ds = dm.datasets["test"]
    item = ds[0]
    assert item["image"].shape == (3, 32, 32) and item["kp2d"].shape == (21, 2)
    kp3d = ds.kp3d[0]
    assert np.allclose(item["kp3d"], kp3d)
    assert np.allclose(item["kp3d_norm"][ROOT_JOINTS["middle_mcp"]], 0, atol=1e-6)
    a, b = REFERENCE_BONES["middle_mcp_pip"]
    assert np.isclose(np.linalg.norm(item["kp3d_norm"][b] - item["kp3d_norm"][a]), 1.0, atol=1e-5)
    assert np.allclose(item["kp3d_norm"] * item["scale_mm"] + item["root_mm"], kp3d, atol=1e-2)
    # the item's 2D joints are the crop keypoints, and their heatmap peaks sit there (within a heatmap pixel)
    _, kp = ds._crop(0)
    assert np.allclose(item["kp2d"][item["kp2d_valid"]], kp[item["kp2d_valid"]])
    heatmaps = encode_heatmaps(torch.as_tensor(item["kp2d"])[None], torch.as_tensor(item["kp2d_valid"])[None],
                               (8, 8), 4, sigma=1.0)[0].numpy()
    peaks = np.array([np.unravel_index(h.argmax(), h.shape)[::-1] for h in heatmaps])
    inside = ((kp > 0) & (kp < 31)).all(axis=1)
    assert np.abs(peaks[inside] - ((kp[inside] + 0.5) / 4 - 0.5)).max() <= 0.51 + 1e-6


def test_canonical_side_mirrors_left_hands_into_right(synth_crops):
    both = _module(synth_crops, canonical_side=None).datasets["train"]
    right = _module(synth_crops, canonical_side="right").datasets["train"]
    left_idx = [i for i in range(len(both)) if SIDES[both.sides[i]] == "left"]
    assert left_idx, "fixture should hold left hands"
    i = left_idx[0]
    a, b = both[i], right[i]
    assert SIDES[a["side"]] == "left" and SIDES[b["side"]] == "right"
    assert np.allclose(b["kp3d"][:, 0], -a["kp3d"][:, 0]) and np.allclose(b["kp3d"][:, 1:], a["kp3d"][:, 1:])
    assert np.allclose(b["image"], a["image"][:, :, ::-1])
    assert {SIDES[right[j]["side"]] for j in range(len(right))} == {"right"}


def test_missing_dataset_without_synth_names_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        _module(tmp_path / "nothing")


def test_dataset_without_3d_is_rejected_with_the_split(synth_crops):
    ds = read_dataset(synth_crops)
    assert ds.manifest["splits"]["test"] > 0
    with pytest.raises(ValueError, match="split 'nope'"):
        _module(synth_crops, splits={"test": "nope"})


@pytest.mark.parametrize("canonical_side", [None, "right"])
def test_crop_affine_maps_the_table_joints_onto_the_item_joints(synth_crops, canonical_side):
    # the image -> crop geometry the 2D metrics invert: the table's 2D joints land on the item's (mirror included)
    from handkit.data.transforms import invert_affine, warp_points

    ds = _module(synth_crops, canonical_side=canonical_side).datasets["test"]
    table = read_dataset(synth_crops)
    for i in range(len(ds)):
        item = ds[i]
        v = item["kp2d_valid"]
        assert np.allclose(warp_points(item["crop_affine"], item["kp2d_image"][v]), item["kp2d"][v], atol=1e-3)
        assert np.allclose(warp_points(invert_affine(item["crop_affine"]), item["kp2d"][v]), item["kp2d_image"][v],
                           atol=1e-3)
        assert np.allclose(item["box_image"], ds.boxes[i])
    assert len(ds) <= table.instances.num_rows
