"""Same seed -> same numbers: the augmentation RNGs follow the run seed (per DataLoader worker), and a
CPU-preset training run reproduces its metrics exactly; another seed gives other numbers."""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import DataLoader

from handkit.cli.train import train
from handkit.data.augment import AugmentConfig
from handkit.data.datamodule import Pose3DDataset
from handkit.data.schema import read_dataset
from tests.conftest import compose_config

TINY = ["preset=cpu", "data.input_size=32", "data.batch_size=4", "model.channels=8", "model.part_channels=8",
        "model.fc_hidden=16", "model.hourglass_depth=2", "logger=csv", "trainer.max_steps=6",
        "trainer.val_check_interval=3", "~callbacks.progress"]
AUGMENT = AugmentConfig(hflip=0.5, scale=0.2, shift=0.1, color_jitter=1.0, noise=1.0, blur=0.5)


class FirstItemOnly(torch.utils.data.Dataset):
    """Item 0 of ``ds``, eight times: only the augmentation tells the items apart."""

    def __init__(self, ds):
        self.ds = ds

    def __len__(self) -> int:
        return 8

    def __getitem__(self, i: int):
        return self.ds[0]


def _augmented(root, seed: int, workers: int = 0, same_item: bool = False) -> np.ndarray:
    torch.manual_seed(seed)
    ds = Pose3DDataset(read_dataset(root), "train", input_size=32, crop_enlarge=1.2, root_joint="middle_mcp",
                       scale_bone="middle_mcp_pip", augment=AUGMENT, cache_images=False, canonical_side="right")
    loader = DataLoader(FirstItemOnly(ds) if same_item else ds, batch_size=4, num_workers=workers, shuffle=False)
    return torch.cat([b["image"] for b in loader]).numpy()


def test_augmentation_follows_the_torch_seed(synth_crops):
    a, b, other = _augmented(synth_crops, 0), _augmented(synth_crops, 0), _augmented(synth_crops, 1)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, other)


def test_augmentation_is_seeded_per_worker(synth_crops):
    a = _augmented(synth_crops, 0, workers=2, same_item=True)
    assert np.array_equal(a, _augmented(synth_crops, 0, workers=2, same_item=True))
    assert not np.array_equal(a[:4], a[4:8])  # batch 0 from worker 0, batch 1 from worker 1: other streams


def _test_metrics(tmp_path, synth_crops, seed: int, name: str) -> dict:
    cfg = compose_config("train", ["experiment=pose3d_full", f"data.root={synth_crops}", f"seed={seed}", *TINY],
                         tmp_path / name)
    return train(cfg)


def test_same_seed_same_metrics_other_seed_other_metrics(tmp_path, synth_crops):
    first = _test_metrics(tmp_path, synth_crops, 0, "a")
    again = _test_metrics(tmp_path, synth_crops, 0, "b")
    other = _test_metrics(tmp_path, synth_crops, 1, "c")
    assert first["metrics"] == again["metrics"]
    assert first["metrics"]["test"] != other["metrics"]["test"]
    rep = first["reproducibility"]
    assert rep["seed"] == 0 and rep["deterministic"] is False and rep["versions"]["torch"] == torch.__version__
    assert other["reproducibility"]["seed"] == 1
