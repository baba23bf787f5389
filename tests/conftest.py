"""Shared fixtures: composed Hydra configs and small synthetic datasets (built once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, open_dict

from handkit.config import CONF_DIR, register_resolvers

# One intra-op thread: the suite's networks are tiny, so a second thread buys little on an idle
# 2-core machine and costs 5-9x when the other core is busy (OpenMP threads spin waiting for it:
# test_pose3dnet's fixed-batch run took 5 s at one thread, 25-59 s at two beside another job).
torch.set_num_threads(1)
register_resolvers()


def compose_config(name: str, overrides: list[str], output_dir: Path) -> DictConfig:
    """Compose ``conf/<name>.yaml`` as the Hydra app would, with outputs under ``output_dir``."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name=name, overrides=overrides, return_hydra_config=True)
    HydraConfig().set_config(cfg)
    with open_dict(cfg):
        cfg.paths.output_dir = str(output_dir)
        cfg.paths.data_dir = str(output_dir / "data")
        del cfg["hydra"]  # the app's cfg carries no hydra node; HydraConfig holds it
    return cfg


@pytest.fixture(scope="session")
def synth_crops(tmp_path_factory) -> Path:
    """48 synthetic hand crops at 64x64 (train/val/test)."""
    from handkit.data.synth import generate_dataset

    return generate_dataset(tmp_path_factory.mktemp("data") / "crops", n=48, seed=3, kind="crops", image_size=64, progress=False)


@pytest.fixture(scope="session")
def synth_scenes(tmp_path_factory) -> Path:
    """40 synthetic upper-body scenes at 128x128 with two hands and a body each (train/val/test)."""
    from handkit.data.synth import generate_dataset

    return generate_dataset(tmp_path_factory.mktemp("data") / "scenes", n=40, seed=5, kind="scenes", image_size=128, progress=False)
