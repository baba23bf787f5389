"""Detection DataModule: batch contract, affine, side-aware flip, fusion channels, lazy setup."""

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from handkit.data.augment import AugmentConfig
from handkit.data.detection_datamodule import DetectionDataModule, DetectionDataset
from handkit.data.fusion import RGBDFusion
from handkit.data.schema import read_dataset
from handkit.data.synth import generate_dataset
from handkit.data.transforms import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    compose_affines,
    hflip_affine,
    letterbox_affine,
    warp_boxes,
    warp_points,
    zoom_shift_affine,
)
from handkit.skeleton import BODY_FLIP_PERM

SIZE = 48  # input px; the images are 64 px, so the letterbox scales by 0.75
NO_PHOTOMETRIC = {"color_jitter": 0.0, "noise": 0.0, "blur": 0.0}


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> Path:
    return generate_dataset(
        tmp_path_factory.mktemp("det") / "scenes",
        n=16,
        seed=1,
        kind="scenes",
        image_size=64,
        split_fractions=(0.5, 0.25, 0.25),
        progress=False,
    )


def _dataset(scenes, augment=None, classes="hand", fusion="rgb", split="train") -> DetectionDataset:
    return DetectionDataset(
        read_dataset(scenes), split, SIZE, RGBDFusion(fusion, 500, 2500), classes, 3, augment
    )


def _wrist_nearest_own_hand(item) -> bool:
    """Each visible body wrist is nearest to the box of its own side (the synthetic hands hang on them)."""
    b, s, kp, vis = (item[k].numpy() for k in ("boxes", "sides", "body_kp", "body_vis"))
    centres = (b[:, :2] + b[:, 2:]) / 2
    d = np.linalg.norm(centres[:, None] - kp[[6, 7]][None], axis=2)  # (M, 2): to left / right wrist
    d[~item["valid"].numpy()] = np.inf
    return all(s[np.argmin(d[:, k])] == k for k in (0, 1) if vis[6 + k])


def test_batch_contract_and_affine(scenes):
    ds = read_dataset(scenes)
    dm = DetectionDataModule(str(scenes), batch_size=4, input_size=SIZE, max_hands=3)
    dm.setup("validate")
    assert set(dm.datasets) == {"val"}  # lazy per-stage setup
    batch = next(iter(dm.val_dataloader()))
    b = len(batch["image_id"])
    shapes = {
        "image": (b, 3, SIZE, SIZE),
        "boxes": (b, 3, 4),
        "labels": (b, 3),
        "sides": (b, 3),
        "valid": (b, 3),
        "body_kp": (b, 10, 2),
        "body_vis": (b, 10),
        "affine": (b, 2, 3),
        "image_id": (b,),
        "gt_boxes_orig": (b, 3, 4),
    }
    dtypes = {
        "labels": torch.long,
        "sides": torch.long,
        "image_id": torch.long,
        "valid": torch.bool,
        "body_vis": torch.bool,
    }
    for k, shape in shapes.items():
        assert tuple(batch[k].shape) == shape, k
        assert batch[k].dtype == dtypes.get(k, torch.float32), k
    inst = ds.instances.to_pandas()
    sids = ds.samples.column("sample_id").to_pylist()
    bodies = ds.bodies.to_pandas().set_index("sample_id")
    for j in range(b):
        rows = inst[inst.sample_id == sids[int(batch["image_id"][j])]]
        n = len(rows)
        assert batch["valid"][j].tolist() == [True] * n + [False] * (3 - n)
        np.testing.assert_allclose(batch["gt_boxes_orig"][j, :n].numpy(), np.stack(rows.bbox_xyxy), atol=1e-6)
        affine = batch["affine"][j].numpy().astype(np.float64)
        np.testing.assert_allclose(
            warp_boxes(affine, batch["gt_boxes_orig"][j, :n].numpy()), batch["boxes"][j, :n], atol=1e-4
        )
        assert batch["sides"][j, :n].tolist() == [{"left": 0, "right": 1}[s] for s in rows.hand_side]
        assert batch["labels"][j].tolist() == [0] * n + [-1] * (3 - n)
        body = bodies.loc[sids[int(batch["image_id"][j])]]
        vis = batch["body_vis"][j].numpy()
        np.testing.assert_array_equal(vis, np.asarray(body.kp2d_state) > 0)  # all inside the image here
        np.testing.assert_allclose(
            batch["body_kp"][j].numpy()[vis],
            warp_points(affine, np.asarray(body.kp2d).reshape(-1, 2))[vis],
            atol=1e-4,
        )
    # letterbox of a 64 px image into 48 px: x' = 0.75 x - 0.125
    np.testing.assert_allclose(batch["affine"][0].numpy(), [[0.75, 0, -0.125], [0, 0.75, -0.125]], atol=1e-6)


def test_flip_swaps_sides_and_body_keypoints(scenes):
    plain = _dataset(scenes)
    flip = _dataset(scenes, AugmentConfig(hflip=1.0, scale=0.0, shift=0.0, **NO_PHOTOMETRIC))
    for i in range(len(plain)):
        a, f = plain[i], flip[i]
        valid = a["valid"]
        assert torch.equal(f["valid"], valid)
        assert f["sides"][valid].tolist() == [1 - s for s in a["sides"][valid].tolist()]
        mirrored = a["boxes"][valid][:, [2, 1, 0, 3]] * torch.tensor([-1.0, 1, -1, 1]) + torch.tensor(
            [SIZE - 1.0, 0, SIZE - 1, 0]
        )
        torch.testing.assert_close(f["boxes"][valid], mirrored, atol=1e-4, rtol=0)
        perm = list(BODY_FLIP_PERM)
        assert torch.equal(f["body_vis"], a["body_vis"][perm])
        expect_kp = a["body_kp"][perm] * torch.tensor([-1.0, 1]) + torch.tensor([SIZE - 1.0, 0])
        torch.testing.assert_close(f["body_kp"][f["body_vis"]], expect_kp[f["body_vis"]], atol=1e-4, rtol=0)
        torch.testing.assert_close(f["image"], a["image"].flip(-1), atol=1e-4, rtol=0)
        np.testing.assert_allclose(
            warp_boxes(f["affine"].double().numpy(), f["gt_boxes_orig"][valid].numpy()),
            f["boxes"][valid],
            atol=1e-4,
        )
        assert _wrist_nearest_own_hand(a) and _wrist_nearest_own_hand(f)


def test_boxes_stay_on_the_hands_under_augmentation(scenes):
    torch.manual_seed(0)
    data = read_dataset(scenes)
    aug = _dataset(scenes, AugmentConfig(hflip=0.5, scale=0.2, shift=0.1, **NO_PHOTOMETRIC))
    flips = 0
    for i in range(len(aug)):
        item = aug[i]
        affine = item["affine"].double().numpy()
        flipped = affine[0, 0] < 0
        flips += flipped
        mask = cv2.imread(str(data.resolve(f"mask/{int(item['image_id']):06d}.png")), cv2.IMREAD_UNCHANGED)
        warped = cv2.warpAffine(mask, affine, (SIZE, SIZE), flags=cv2.INTER_NEAREST)
        for box, side, ok in zip(item["boxes"].numpy(), item["sides"].tolist(), item["valid"].tolist()):
            if not ok:
                continue
            label = 2 + (1 - side if flipped else side)  # mask labels: 2 left hand, 3 right hand (unflipped)
            ys, xs = np.nonzero(warped == label)
            inside = (xs >= box[0] - 0.5) & (xs <= box[2] + 0.5) & (ys >= box[1] - 0.5) & (ys <= box[3] + 0.5)
            assert inside.mean() >= 0.95
        assert _wrist_nearest_own_hand(item)
    assert 0 < flips < len(aug)


def test_classes_sides_and_depth_fusion(scenes):
    item = _dataset(scenes, classes="sides", fusion="depth", split="test")[0]
    valid = item["valid"]
    assert torch.equal(item["labels"][valid], item["sides"][valid]) and (item["labels"][~valid] == -1).all()
    pixels = (item["image"].numpy() * IMAGENET_STD[:, None, None] + IMAGENET_MEAN[:, None, None]) * 255
    np.testing.assert_allclose(pixels[0], pixels[1], atol=1e-3)  # D' replicated
    np.testing.assert_allclose(pixels[0], pixels[2], atol=1e-3)
    depth = cv2.imread(
        str(read_dataset(scenes).resolve(f"depth/{int(item['image_id']):06d}.png")), cv2.IMREAD_UNCHANGED
    )
    expect = 255 - np.rint((np.clip(depth.astype(float), 500, 2500) - 500) * 255 / 2000)
    # the letterboxed centre pixel (24, 24) samples source pixel 24/0.75 + 1/6 -> nearest (32, 32)
    assert abs(pixels[0, 24, 24] - expect[32, 32]) < 1e-3


def test_synth_generation_and_bad_input(tmp_path, scenes):
    dm = DetectionDataModule(
        str(tmp_path / "gen"),
        input_size=32,
        max_hands=2,
        synth={"n": 6, "image_size": 48, "split_fractions": (1, 1, 0), "progress": False},
    )
    dm.prepare_data()
    assert (tmp_path / "gen" / "manifest.json").is_file()
    dm.setup("fit")
    assert set(dm.datasets) == {"train", "val"} and len(dm.datasets["train"]) + len(dm.datasets["val"]) == 6
    with pytest.raises(ValueError, match="more than max_hands=1"):
        DetectionDataset(read_dataset(scenes), "train", SIZE, RGBDFusion(), "hand", 1, None)
    with pytest.raises(ValueError, match="classes must be one of"):
        DetectionDataModule(str(scenes), classes="left_right")
    with pytest.raises(ValueError, match="no samples in split 'holdout'"):
        _dataset(scenes, split="holdout")
    with pytest.raises(ValueError, match="fusion mode"):
        DetectionDataModule(str(scenes), fusion="hsv4")


def test_affine_helpers_hand_computed():
    # 100 x 50 into 50²: s = 0.5, x' = 0.5 x - 0.25, y' = 0.5 y + 12.25 (12.5 px bars above and below)
    lb = letterbox_affine(100, 50, 50)
    np.testing.assert_allclose(lb, [[0.5, 0, -0.25], [0, 0.5, 12.25]])
    np.testing.assert_allclose(
        warp_points(lb, np.array([[-0.5, -0.5], [99.5, 49.5]])), [[-0.5, 12.0], [49.5, 37.0]]
    )
    # then zoom x2 about the centre 24.5 and shift by (1, -2): x'' = 2 x' - 24.5 + 1 = x - 24,
    # y'' = 2 y' - 24.5 - 2 = y - 2; then mirror: 49 - x'' = 73 - x
    a = compose_affines(lb, zoom_shift_affine(50, 2.0, 1.0, -2.0), hflip_affine(50))
    np.testing.assert_allclose(a, [[-1.0, 0, 73], [0, 1.0, -2]])
    np.testing.assert_allclose(warp_boxes(a, np.array([[10.0, 10, 30, 20]])), [[43.0, 8, 63, 18]])
